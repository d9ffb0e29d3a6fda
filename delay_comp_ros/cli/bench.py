"""``delay-comp bench``: latency of the predictors and speed of batched simulation, as tables."""

from __future__ import annotations

import argparse

import numpy as np

from delay_comp_ros.core import defaults
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate, simulate_batch
from delay_comp_ros.studies.bench import consecutive_states, sample_states, time_predictor
from delay_comp_ros.studies.paper import PAPER_DX, PAPER_TABLE_II


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``bench predictors`` and ``bench batch``."""
    p = sub.add_parser(
        "bench", help="benchmarks (tables, not tests)", description="Benchmarks printed as tables."
    )
    bsub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    q = bsub.add_parser(
        "predictors",
        help="ms per control step: exact vs fixed_point at the paper's dx",
        description="Whole control step (all predictors of the cascade and the commands) "
        "for exact and fixed_point at dx = 0.01, 0.005, 0.001, 0.0005, side by side.",
    )
    q.add_argument(
        "--samples", type=int, default=1000, help="control steps timed per method (default 1000)"
    )
    q.add_argument(
        "--fixed-point-samples",
        type=int,
        default=100,
        help="control steps timed for fixed_point, which is slow (default 100)",
    )
    q.add_argument("--system", default="unicycle")
    q.set_defaults(func=run_predictors)
    b = bsub.add_parser(
        "batch",
        help="batched closed loops (100 x 10 s by default)",
        description="B closed loops of T seconds with the compiled exact predictor.",
    )
    b.add_argument("--trajectories", type=int, default=100)
    b.add_argument("--T", type=float, default=defaults.T)
    b.add_argument("--noise", type=float, default=0.2)
    b.set_defaults(func=run_batch)


def run_predictors(args: argparse.Namespace) -> int:
    """Print ms per control step and the fixed point's distance to exact."""
    scenario = Scenario(system=args.system)
    system, controller, delays, _ = build(scenario)
    samples = sample_states(scenario, args.samples)
    exact = make_predictor("exact", system, controller, delays)
    ms_exact, p_exact, _ = time_predictor(exact, samples)
    every = max(len(samples) // max(args.fixed_point_samples, 1), 1)
    fp_samples = samples[::every]
    p_exact_fp = p_exact[::every]
    print(
        f"{system.name}, delays {delays.seconds} s, dt {delays.dt} s; "
        f"median ms per whole control step (exact: {len(samples)} steps, "
        f"fixed_point: {len(fp_samples)} steps)\n"
    )
    print(
        "| method | dx | ms / step (here) | paper Table II ms | exact is x faster "
        "| max |P - P_exact| | iterations |"
    )
    print("|---|---|---|---|---|---|---|")
    print(f"| exact | dt = {delays.dt} | {ms_exact:.4f} | — | 1 | 0 | — |")
    for label, ms in variant_rows(args.system, args.samples):
        print(f"| {label} | dt = {delays.dt} | {ms:.4f} | — | {ms / ms_exact:.2f} | — | — |")
    for j, dx in enumerate(PAPER_DX):
        fp = make_predictor("fixed_point", system, controller, delays, dx=dx)
        ms, p_fp, iters = time_predictor(fp, fp_samples)
        err = float(np.max(np.abs(p_fp - p_exact_fp)))
        print(
            f"| fixed_point | {dx} | {ms:.3f} | {PAPER_TABLE_II['fixed_point'][j]} "
            f"| {ms / ms_exact:.0f} | {err:.3e} | {iters:.1f} |"
        )
    return 0


#: the actuator model of the bench's row (every stage active)
BENCH_ACTUATORS = {
    "inputs": [
        {"gain": 0.9, "tau": 0.05, "max_rate": 20.0, "max_value": 10.0},
        {"gain": 1.1, "tau": 0.1, "max_rate": 20.0, "max_value": 10.0},
    ]
}


def variant_rows(system: str, samples: int) -> list[tuple[str, float]]:
    """ms per control step of exact with an actuator model (consecutive steps, as in a loop),
    of exact without it on the same steps, and with dead times off the dt grid; the last
    column divides by plain exact's."""
    if system != "unicycle":
        return []
    rows = []
    acting = Scenario(actuators=BENCH_ACTUATORS, T=max(samples, 1) * defaults.DT + 1.0)
    system_, controller, delays, predictor = build(acting)
    run = simulate(acting, predictor=predictor)
    every = consecutive_states(run, delays, samples)
    fresh = make_predictor("exact", system_, controller, delays, acting.make_actuators(2))
    rows.append(
        ("exact + actuators (gain, lag, rate limit, saturation)", time_predictor(fresh, every)[0])
    )
    same = make_predictor("exact", system_, controller, delays)
    rows.append(
        ("exact, the same consecutive steps without a model", time_predictor(same, every)[0])
    )
    off = Scenario(delays=(0.2505, 0.6005))
    system_, controller, delays, _ = build(off)
    exact_off = make_predictor("exact", system_, controller, delays)
    rows.append(
        (
            "exact, dead times 0.2505 / 0.6005 s (off the grid)",
            time_predictor(exact_off, sample_states(off, samples))[0],
        )
    )
    return rows


def run_batch(args: argparse.Namespace) -> int:
    """Print the wall time of B closed loops."""
    scenario = Scenario(T=args.T)
    system, controller, delays, _ = build(scenario)
    rng = np.random.default_rng(0)
    x0 = 1.0 + rng.uniform(-0.2, 0.2, size=(args.trajectories, system.n))
    simulate_batch(system, controller, delays, x0[:1], 10, noise=args.noise)  # compile
    result = simulate_batch(system, controller, delays, x0, scenario.n_steps, noise=args.noise)
    print("| trajectories | T [s] | dt [s] | steps each | wall [s] | final |X| mean |")
    print("|---|---|---|---|---|---|")
    final = np.linalg.norm(result.x[:, -1], axis=-1).mean()
    print(
        f"| {args.trajectories} | {args.T} | {delays.dt} | {scenario.n_steps} "
        f"| {result.wall_time:.2f} | {final:.3e} |"
    )
    return 0
