"""How low a model's largest e_2 can go on the isotropic Husky: python scripts/model_ceiling.py
[OUT.json [X,Y,YAW]].

The run is results/physics/isotropic/figure8's (the identified model driving, 30 s), or with a
goal X,Y,YAW that goal's of results/physics/isotropic (the approach law, 32 s). On it, each
model is run over 0.6 s from every recorded state with the commands that acted, against the
recorded state (the models' own errors, docs/physics.md "Model mismatch"):

- the unit-gain unicycle and the identified model (studies.physics.same_run, as the results);
- a perfect steady-state map: the body twist (yaw rate, forward and sideways speed) that the
  plant itself settles to under each held command, measured on a grid of commands and
  interpolated, behind the true dead times and the identified lags: the best any model of the
  form "dead time, lag, then a kinematic map of the applied command" can do;
- a rigid body on Coulomb contacts: the base as one planar body (mass, yaw inertia and centre of
  mass summed from the engine's links, each contact's normal force read from the engine at
  rest), the wheels' surface speeds the drive's targets, the contacts' friction the plant's
  (physics/tyres.py), its velocities run on from rest under the applied commands.

Nothing in the last two is identified: both read the plant, which a predictor cannot.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.cli import build_parser
from delay_comp_ros.cli.physics import scenario_from_args
from delay_comp_ros.cli.plant import options_from_args
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant
from delay_comp_ros.studies import physics

MODEL = "results/physics/isotropic/husky_isotropic.yaml"
RUN = (
    "physics --x0 0,0,0 --dt 0.01 --predictors exact --plants husky --contact isotropic "
    f"--drive none --wheel-separation-multiplier 1.875 --robot-model {MODEL}"
)
FIGURE_EIGHT = " --reference figure8 --T 30"
GOAL = " --goal={} --goal-law approach --goal-tolerance 0.02,2 --T 32"
TRUE_DELAYS = (0.25, 0.6)
H = 1e-3  # the oracles' integration step, s
Array = np.ndarray[Any, np.dtype[np.float64]]


def body_twists(x: Array, dt: float) -> Array:
    """(yaw rate, forward, sideways speed) of each step of a pose record, in the base frame."""
    d = np.diff(x, axis=0) / dt
    th = 0.5 * (x[:-1, 2] + x[1:, 2])
    fwd = d[:, 0] * np.cos(th) + d[:, 1] * np.sin(th)
    side = -d[:, 0] * np.sin(th) + d[:, 1] * np.cos(th)
    return np.stack([d[:, 2], fwd, side], axis=1)


def steady_map(options: PhysicsOptions, omegas: Array, speeds: Array) -> Array:
    """The plant's settled body twist under each held (omega, v) of the grid (1.5 s, the last
    0.5 s averaged)."""
    out = np.zeros((omegas.size, speeds.size, 3))
    delays = Delays((0.01, 0.01), 0.01)
    for i, w in enumerate(omegas):
        for j, v in enumerate(speeds):
            plant = PhysicsPlant(delays, [0.0, 0.0, 0.0], options=options)
            x = np.array([plant.step(np.array([w, v])).copy() for _ in range(200)])
            plant.close()
            out[i, j] = body_twists(x[-51:], 0.01).mean(axis=0)
    return out


def bilinear(grid: Array, omegas: Array, speeds: Array, a: Array) -> Array:
    """The grid's twist at applied commands a (S, 2), clamped to the grid."""
    fi = np.interp(a[:, 0], omegas, np.arange(omegas.size))
    fj = np.interp(a[:, 1], speeds, np.arange(speeds.size))
    i0 = np.minimum(fi.astype(int), omegas.size - 2)
    j0 = np.minimum(fj.astype(int), speeds.size - 2)
    p, q = (fi - i0)[:, None], (fj - j0)[:, None]
    return np.asarray(
        (1 - p) * (1 - q) * grid[i0, j0]
        + p * (1 - q) * grid[i0 + 1, j0]
        + (1 - p) * q * grid[i0, j0 + 1]
        + p * q * grid[i0 + 1, j0 + 1]
    )


def applied(u: Array, dt: float, delays: tuple[float, ...], taus: tuple[float, ...]) -> Array:
    """What acts on the robot every H s: commands u (N, m) behind the dead times, then a
    first-order lag per input (tau 0: none)."""
    n = round(u.shape[0] * dt / H)
    t = np.arange(n) * H
    out = np.zeros((n, u.shape[1]))
    for i, (delay, tau) in enumerate(zip(delays, taus, strict=True)):
        k = np.floor((t - delay) / dt + 1e-9).astype(int)
        q = np.where(k >= 0, u[np.clip(k, 0, u.shape[0] - 1), i], 0.0)
        if tau <= 0.0:
            out[:, i] = q
            continue
        alpha, state = math.exp(-H / tau), 0.0
        for j in range(n):
            state = alpha * state + (1.0 - alpha) * q[j]
            out[j, i] = state
    return out


@dataclass
class RigidBase:
    """The base as one planar body on point contacts with the plant's isotropic friction."""

    mass: float
    inertia: float  # yaw, about the centre of mass
    com_x: float  # the centre of mass ahead of the base frame
    contacts: Array  # (C, 2) contact points in the base frame
    normal: Array  # (C,) each contact's normal force at rest
    mu: float
    slip_velocity: float
    half_track: float  # the drive's effective half track: surface speed v -/+ half_track omega

    def rates(self, twist: Array, a: Array) -> Array:
        """d/dt of the body twist (S, 3: forward, sideways, yaw rate) under applied (omega, v)."""
        fwd, side, yaw = twist[:, 0:1], twist[:, 1:2], twist[:, 2:3]
        px, py = self.contacts[None, :, 0], self.contacts[None, :, 1]
        surface = a[:, 1:2] - np.sign(py) * self.half_track * a[:, 0:1]
        sx, sy = fwd - yaw * py - surface, side + yaw * px
        scale = -self.mu * self.normal[None] / np.maximum(np.hypot(sx, sy), self.slip_velocity)
        fx, fy = scale * sx, scale * sy
        yaw_acc = ((px - self.com_x) * fy - py * fx).sum(axis=1) / self.inertia
        r = twist[:, 2]
        d_fwd = fx.sum(axis=1) / self.mass + r * (twist[:, 1] + r * self.com_x)
        d_side = fy.sum(axis=1) / self.mass - r * twist[:, 0] - yaw_acc * self.com_x
        return np.stack([d_fwd, d_side, yaw_acc], axis=1)


def rigid_base(options: PhysicsOptions) -> RigidBase:
    """The plant's base read from the engine: links' masses, inertias and centres summed, the
    contacts and their normal forces after 0.5 s at rest."""
    plant = PhysicsPlant(Delays((0.01, 0.01), 0.01), [0.0, 0.0, 0.0], options=options)
    world = plant.world
    pb, robot, client = world.pb, world.robot, world.client
    parts = []  # (mass, x, y, yaw inertia about its own centre)
    base = pb.getDynamicsInfo(robot, -1, physicsClientId=client)
    parts.append((base[0], base[3][0], base[3][1], base[2][2]))
    for j in range(pb.getNumJoints(robot, physicsClientId=client)):
        info = pb.getDynamicsInfo(robot, j, physicsClientId=client)
        pos = pb.getLinkState(robot, j, physicsClientId=client)[0]
        parts.append((info[0], pos[0], pos[1], info[2][2]))
    mass = sum(p[0] for p in parts)
    cx = sum(p[0] * p[1] for p in parts) / mass
    cy = sum(p[0] * p[2] for p in parts) / mass
    inertia = sum(p[3] + p[0] * ((p[1] - cx) ** 2 + (p[2] - cy) ** 2) for p in parts)
    for _ in range(500):
        pb.stepSimulation(physicsClientId=client)
    points = [c for c in pb.getContactPoints(bodyA=robot, physicsClientId=client) if c[9] > 0]
    tyres = plant.tyres
    assert tyres is not None, "the isotropic contact model is needed"
    mu = float(np.mean([tyres.mu[c[3]] for c in points]))
    out = RigidBase(
        mass,
        inertia,
        cx,
        np.array([[c[5][0], c[5][1]] for c in points]),
        np.array([c[9] for c in points]),
        mu,
        tyres.slip_velocity,
        plant.drive.track_width / 2.0,
    )
    plant.close()
    return out


def open_loop_twists(body: RigidBase, a: Array, every: int) -> Array:
    """The body's twist at every ``every``-th H step, run from rest under the applied a."""
    twist = np.zeros((1, 3))
    out = np.zeros((a.shape[0] // every + 1, 3))
    for j in range(a.shape[0]):
        if j % every == 0:
            out[j // every] = twist[0]
        twist = twist + H * body.rates(twist, a[j : j + 1])
    out[-1] = twist[0]
    return out


def errors(x: Array, dt: float, horizon: float, a: Array, twist_of: Any, twists: Any) -> Array:
    """|model - record| ``horizon`` after every step; twist_of(twist, a) -> (twist, its rate)."""
    steps = round(horizon / dt)
    ks = np.arange(x.shape[0] - 1 - steps)
    pose = x[ks].copy()
    twist = twists[ks].copy() if twists is not None else np.zeros((ks.size, 3))
    every = round(dt / H)
    for j in range(round(horizon / H)):
        now = a[np.minimum(ks * every + j, a.shape[0] - 1)]
        twist, rate = twist_of(twist, now)
        th = pose[:, 2] + 0.5 * twist[:, 2] * H
        pose[:, 0] += (twist[:, 0] * np.cos(th) - twist[:, 1] * np.sin(th)) * H
        pose[:, 1] += (twist[:, 0] * np.sin(th) + twist[:, 1] * np.cos(th)) * H
        pose[:, 2] += twist[:, 2] * H
        twist = twist + H * rate
    return np.asarray(np.linalg.norm(pose - x[ks + steps], axis=1))


def summary(e: Array, t: Array, unit_max: float) -> dict[str, float]:
    """Max, mean, max after 3 s and the max's ratio to the unit-gain model's."""
    late = e[t[: e.size] > 3.0]
    return {
        "max_e2": float(e.max()),
        "mean_e2": float(e.mean()),
        "max_e2_after_3s": float(late.max()),
        "ratio_to_unit_gain": float(e.max() / unit_max),
    }


def main() -> int:
    start = time.perf_counter()
    run = RUN + (GOAL.format(sys.argv[2]) if len(sys.argv) > 2 else FIGURE_EIGHT)
    args = build_parser().parse_args(run.split())
    model_path, args.robot_model = args.robot_model, None
    scenario, options = scenario_from_args(args), options_from_args(args)
    model = RobotModel.load(model_path, 2)
    print(f"delay-comp {run} ...", flush=True)
    result, _ = physics.loop_result(scenario, "husky", options, None, model)
    t, x, u, dt = result.t, result.x, result.u, scenario.dt
    rows: dict[str, dict[str, float]] = {}
    own = physics.same_run(result, scenario, model)
    unit_max = float(own[physics.UNIT_GAIN]["max_error"][1])
    for name in (physics.UNIT_GAIN, "robot model"):
        errs = physics.model_errors(
            result,
            *(
                (make_system(scenario.system), scenario.make_delays(), None)
                if name == physics.UNIT_GAIN
                else (
                    model.predictor_system(make_system(scenario.system)),
                    Delays(tuple(model.delays), dt),
                    model.actuators,
                )
            ),
            initial_history=scenario.initial_history,
        )
        te, e = errs[1]
        late = e[te > 3.0 + 0.6]
        rows[name] = {
            "max_e2": float(e.max()),
            "mean_e2": float(e.mean()),
            "max_e2_after_3s": float(late.max()),
            "ratio_to_unit_gain": float(e.max() / unit_max),
        }
    taus = tuple(float(a.tau) for a in model.actuators.inputs)
    print("the plant's steady-state map (225 held commands) ...", flush=True)
    omegas, speeds = np.linspace(-3.5, 3.5, 15), np.linspace(-1.4, 1.4, 15)
    grid = steady_map(options, omegas, speeds)
    lagged = applied(u, dt, TRUE_DELAYS, taus)

    def mapped(twist: Array, a: Array) -> tuple[Array, Array]:
        yaw_fwd_side = bilinear(grid, omegas, speeds, a)
        return yaw_fwd_side[:, [1, 2, 0]], np.zeros_like(twist)

    e = errors(x, dt, 0.6, lagged, mapped, None)
    rows["perfect steady-state map (true dead times, identified lags)"] = summary(e, t, unit_max)
    print("the rigid body on Coulomb contacts ...", flush=True)
    body = rigid_base(options)
    raw = applied(u, dt, TRUE_DELAYS, (0.0, 0.0))
    twists = open_loop_twists(body, raw, round(dt / H))
    e = errors(x, dt, 0.6, raw, lambda tw, a: (tw, body.rates(tw, a)), twists)
    rows["rigid body on Coulomb contacts (the engine's masses and loads)"] = summary(e, t, unit_max)
    print("| on the identified model's run | max e_2 | / unit-gain | mean e_2 | max after 3 s |")
    print("|---|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['max_e2']:.4f} | {r['ratio_to_unit_gain']:.2f} | "
            f"{r['mean_e2']:.4f} | {r['max_e2_after_3s']:.4f} |"
        )
    print(
        f"rigid body: mass {body.mass:.2f} kg, yaw inertia {body.inertia:.3f} kg m^2, centre "
        f"{body.com_x:+.4f} m, {body.normal.size} contacts, mu {body.mu:g}; "
        f"wall {time.perf_counter() - start:.0f} s"
    )
    if len(sys.argv) > 1:
        rigid = {"mass": body.mass, "inertia": body.inertia, "com_x": body.com_x}
        meta = {"run": "delay-comp " + run, "rigid_body": rigid}
        Path(sys.argv[1]).write_text(json.dumps({**meta, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
