"""A robot's identified model: its system, the dead time of each input and the actuators behind.

The YAML file (docs/timing.md, "Robot model") has the top-level keys ``system`` (a system's
name), ``delays`` (D_1..D_m in seconds, >= 0, not necessarily multiples of any dt), ``inputs``
(one actuator entry per input, the keys of ``ActuatorModel.from_dict``), ``icr_offset``
(optional, m, unicycle only: the base frame ahead of the point a skid-steer base turns about,
core/skid_steer.py) and ``identified`` (optional, free form: how the model was found). Bad
input is one ConfigError naming the key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.skid_steer import SkidSteer, check_system_offset
from delay_comp_ros.core.systems import System

__all__ = ["ROBOT_MODEL_KEYS", "RobotModel"]

#: the top-level keys of a robot-model file
ROBOT_MODEL_KEYS = ("system", "delays", "inputs", "icr_offset", "identified")
#: where the errors of a robot model point
WHERE = "robot_model"


def _delays(value: Any, m: int) -> tuple[float, ...]:
    """The dead times: m finite numbers >= 0."""
    where = f"{WHERE}.delays"
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{where}: {value!r} not accepted; give a list of {m} delays in s")
    if len(value) != m:
        raise ConfigError(
            f"{where}: {len(value)} delays not accepted for a system with {m} inputs; give one "
            "per input"
        )
    out = []
    for i, d in enumerate(value):
        ok = isinstance(d, int | float) and not isinstance(d, bool) and math.isfinite(d)
        if not ok or d < 0:
            raise ConfigError(f"{where}[{i}]: {d!r} not accepted; give a finite delay >= 0 s")
        out.append(float(d))
    return tuple(out)


def _names(entries: Any) -> tuple[str, ...]:
    """The entries' labels (``name``), empty where one has none."""
    if not isinstance(entries, list | tuple):
        return ()
    names = [e.get("name") if isinstance(e, Mapping) else None for e in entries]
    return tuple(n if isinstance(n, str) else "" for n in names)


@dataclass(frozen=True)
class RobotModel:
    """System name, dead times D_i (s), the actuator model, and how they were identified."""

    system: str
    delays: tuple[float, ...]
    actuators: ActuatorModel
    identified: dict[str, Any] = field(default_factory=dict)
    names: tuple[str, ...] = ()  # the inputs' labels (the entries' ``name``)
    icr_offset: float = 0.0  # m: the base frame ahead of the point the base turns about

    def __post_init__(self) -> None:
        object.__setattr__(self, "delays", _delays(list(self.delays), self.actuators.m))
        offset = check_system_offset(self.icr_offset, self.system, f"{WHERE}.icr_offset")
        object.__setattr__(self, "icr_offset", offset)

    def predictor_system(self, system: System) -> System:
        """The system a predictor with this model integrates: ``system``, or the skid-steer
        base (core/skid_steer.py) where the model has an icr_offset."""
        return SkidSteer(self.icr_offset) if self.icr_offset != 0.0 else system

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.actuators.m

    @classmethod
    def from_dict(cls, mapping: Any, m: int | None = None) -> RobotModel:
        """From the file's mapping; ``m`` the system's number of inputs (None: the named
        system's). Raises ConfigError naming the key."""
        if not isinstance(mapping, Mapping):
            raise ConfigError(
                f"{WHERE}: {mapping!r} not accepted; give a mapping with the keys "
                f"{', '.join(ROBOT_MODEL_KEYS)}"
            )
        unknown = sorted(str(key) for key in set(mapping) - set(ROBOT_MODEL_KEYS))
        if unknown:
            raise ConfigError(
                f"{WHERE}: unknown key(s) {unknown} not accepted; give "
                f"{', '.join(ROBOT_MODEL_KEYS)}"
            )
        system = mapping.get("system", "unicycle")
        if not isinstance(system, str) or not system:
            raise ConfigError(f"{WHERE}.system: {system!r} not accepted; give a system's name")
        if m is None:
            from delay_comp_ros.core.registry import make_system

            m = make_system(system).m
        for key in ("delays", "inputs"):
            if key not in mapping:
                raise ConfigError(f"{WHERE}.{key}: missing; give one entry per input ({m})")
        delays = _delays(mapping["delays"], m)
        actuators = ActuatorModel.from_entries(mapping["inputs"], m, f"{WHERE}.inputs")
        identified = mapping.get("identified") or {}
        if not isinstance(identified, Mapping):
            raise ConfigError(
                f"{WHERE}.identified: {identified!r} not accepted; give a mapping (or leave it out)"
            )
        offset = mapping.get("icr_offset", 0.0)
        names = _names(mapping["inputs"])
        return cls(system, delays, actuators, dict(identified), names, offset)

    def to_dict(self) -> dict[str, Any]:
        """The mapping ``from_dict`` reads back."""
        out: dict[str, Any] = {
            "system": self.system,
            "delays": list(self.delays),
            "inputs": self.actuators.to_dict(self.names)["inputs"],
        }
        if self.icr_offset != 0.0:
            out["icr_offset"] = self.icr_offset
        if self.identified:
            out["identified"] = self.identified
        return out

    def actuator_mapping(self) -> dict[str, Any]:
        """The actuators as ``Scenario(actuators=...)`` takes them."""
        return self.actuators.to_dict(self.names)

    def check_inputs(self, m: int, where: str) -> None:
        """Refuse a model for another number of inputs than m."""
        if self.m != m:
            raise ConfigError(
                f"{WHERE}: a model of {self.m} inputs not accepted for {where} with {m} inputs; "
                "give one entry per input"
            )

    @classmethod
    def load(cls, path: Path | str, m: int | None = None) -> RobotModel:
        """From a YAML file (ConfigError when unreadable or invalid)."""
        import yaml

        try:
            data = yaml.safe_load(Path(path).read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
            reason = " ".join(str(err).split())
            raise ConfigError(
                f"{WHERE}: {str(path)!r} not accepted ({reason}); give a readable YAML file"
            ) from None
        return cls.from_dict(data, m)

    def dump(self, path: Path | str, header: Sequence[str] = ()) -> Path:
        """Write the YAML file (``header``: comment lines above it); returns the path."""
        import yaml

        path = Path(path)
        lines = [f"# {line}" for line in header]
        body = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join([*lines, body]) if lines else body)
        return path
