"""``delay-comp reproduce``: the sizes of a full and a quick run and the training recipes.

The paper's Table I, Table II and Figure 1, regenerated (SPEC §4, §5), are made by the stages of
``studies.reproduce_pipeline``: ``reproduce_training`` (dataset, training),
``reproduce_evaluation`` (Table I, Table II), ``reproduce_figure`` (Figure 1), with the Markdown
of ``reproduce_tables`` and the results page of ``reproduce_report``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

#: One training recipe = the stages of ``delay-comp train`` per kind, in order. Keys are train
#: options (epochs, batch, lr, gamma, epoch_fraction, early_weight, early_steps, model), plus
#: "init": start from the previous stage's checkpoint, "on_policy": add pairs from loops closed
#: by the previous stage's models (``delay-comp dataset --rollout KIND``), and per kind
#: "input_resampling" of its dataset. "shipped" is the recipe of the shipped models (model card).
RECIPES: dict[str, dict[str, list[dict[str, Any]]]] = {
    "paper": {
        kind: [{"epochs": 30, "batch": 32, "lr": 1e-3, "gamma": 0.93}]
        for kind in ("fno", "deeponet", "deeponet_compact")
    },
    "shipped": {
        "fno": [
            {
                "epochs": 20,
                "batch": 32,
                "lr": 4e-3,
                "gamma": 0.78,
                "epoch_fraction": 0.25,
                "model": {"head": "integral"},
                "input_resampling": "average",
            },
            {
                "init": True,
                "epochs": 30,
                "batch": 64,
                "lr": 2e-3,
                "gamma": 0.85,
                "epoch_fraction": 0.25,
            },
        ],
        "deeponet": [
            {"epochs": 12, "batch": 128, "lr": 1e-3, "gamma": 0.75, "epoch_fraction": 0.25},
            {
                "init": True,
                "epochs": 12,
                "batch": 128,
                "lr": 5e-4,
                "gamma": 0.8,
                "epoch_fraction": 0.25,
                "early_weight": 10,
                "early_steps": 1500,
            },
        ],
        "deeponet_compact": [
            {
                "epochs": 60,
                "batch": 128,
                "lr": 2e-3,
                "gamma": 0.93,
                "epoch_fraction": 0.5,
                "early_weight": 10,
                "early_steps": 1500,
            },
        ],
    },
}
#: the shipped FNO's first stage, then an on-policy round (DAgger-style: loops closed by the
#: stage-1 models, labelled by the exact operator) in place of the plain continuation
RECIPES["on_policy"] = {
    **RECIPES["shipped"],
    "fno": [
        RECIPES["shipped"]["fno"][0],
        # the same pairs per epoch: half of them now come from the on-policy file
        {**RECIPES["shipped"]["fno"][1], "on_policy": True, "epoch_fraction": 0.125},
    ],
}
#: options of every stage of a quick run (tiny models, 2 epochs)
QUICK_STAGE = {"epochs": 2, "batch": 64, "epoch_fraction": 1.0}
QUICK_MODELS = {
    "fno": {"width": 8, "modes": 4, "layers": 2},
    "deeponet": {"width": 8},
    "deeponet_compact": {"width": 8},
}


def recipe_stages(recipe: str, kind: str, quick: bool, epochs: int | None) -> list[dict[str, Any]]:
    """The training stages of one kind: the recipe's, shrunk for a quick run, epochs overridden."""
    stages = [dict(st, model=dict(st.get("model", {}))) for st in RECIPES[recipe][kind]]
    for st in stages:
        if quick:
            st.update(QUICK_STAGE)
            if not st.get("init"):  # a stage from a checkpoint keeps its architecture
                st["model"].update(QUICK_MODELS[kind])
            if "early_steps" in st:
                st["early_steps"] = 200
        if epochs is not None:
            st["epochs"] = epochs
    return stages


def resampling_of(recipe: str, kind: str) -> str:
    """Input resampling of the dataset a kind trains on."""
    return str(RECIPES[recipe][kind][0].get("input_resampling", "point"))


@dataclass
class ReproduceConfig:
    """Sizes and seeds of a run; defaults are the paper's (SPEC §4, §5)."""

    trajectories: int = 100
    T_data: float = 10.0
    noise: float = 0.2
    nx: int = 101
    seed: int = 0
    kinds: tuple[str, ...] = ("fno", "deeponet")
    recipe: str = "shipped"
    #: overrides the epochs of every training stage when set
    epochs: int | None = None
    train_threads: int = 2
    #: torch device of the trainings (auto, cpu, cuda); checkpoints are saved from the CPU
    device: str = "cpu"
    test_trajectories: int = 25
    #: Table I's fixed_point loops: the first of the test trajectories (its L2 against exact's is
    #: taken on the same ones)
    table1_fixed_point_trajectories: int = 25
    test_seed: int = 1000
    T_test: float = 10.0
    table2_samples: int = 1000
    table2_fixed_point_samples: int = 100
    T_table2: float = 10.0
    figure_predictors: tuple[str, ...] = ("exact", "fno", "deeponet")
    quick: bool = False
    use_shipped_models: bool = False

    @classmethod
    def quick_run(cls) -> ReproduceConfig:
        """The same pipeline at a size CI affords (Table I and Figure 1 over 1 s: fixed_point
        costs about 10 ms a step on one thread)."""
        return cls(
            trajectories=4,
            T_data=2.0,
            test_trajectories=2,
            table1_fixed_point_trajectories=1,
            T_test=1.0,
            table2_samples=50,
            table2_fixed_point_samples=5,
            T_table2=2.0,
            quick=True,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain types."""
        return asdict(self)


def grid_points(dx: float) -> int:
    """Grid points of a window at spacing dx (1/dx + 1)."""
    return round(1.0 / dx) + 1
