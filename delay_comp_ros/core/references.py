"""References r(t) for the unicycle: a goal pose, or a timed path (circle, figure-eight, samples).

A reference is encoded as one float array (``params``) that the compiled laws read
(``controllers.guided_kernel``), so the exact cascade evaluates r at each predicted time; the
same array serves the numpy side. ``reference_at(params, t)`` gives
(x_r, y_r, theta_r, v_r, omega_r, active): ``active`` 0 means "hold the pose" (before a timed
reference starts, after it ends, and for a goal), 1 means "follow" with feed-forward v_r, omega_r.
An approach (``KIND_APPROACH``, core/approach.py) is a path into a goal that stays active before
its start and after its end, with no feed-forward: the tracking law holds its first / last pose.
Its poses carry their speed and turn rate, interpolated like the poses, so that r(t) is
continuous: a grid time that falls on a stamp gives the same r on either side of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

#: layout of the params array: the law, its gains, the reference kind, then the reference data
IDX_LAW = 0
IDX_GAMMA, IDX_K, IDX_H, IDX_EMIN, IDX_KROT = 1, 2, 3, 4, 5
IDX_KX, IDX_KY, IDX_KTH = 6, 7, 8
IDX_VMAX, IDX_WMAX = 9, 10
IDX_KIND = 11
IDX_DATA = 12
#: laws (params[IDX_LAW]): the base controller as is, zero commands, goal laws, tracking
LAW_BASE, LAW_HOLD, LAW_POLAR, LAW_POMET_GOAL, LAW_KANAYAMA = 0, 1, 2, 3, 4
#: reference kinds (params[IDX_KIND])
KIND_GOAL, KIND_CIRCLE, KIND_FIGURE8, KIND_PATH, KIND_APPROACH = 0, 1, 2, 3, 4
#: relative distance below which a time is taken to be a path's stamp (round-off of k dt + D)
STAMP_TIE = 1e-9
#: the kinds whose data are sampled poses (n, t[n], x[n], y[n], theta[n])
SAMPLED_KINDS = (KIND_PATH, KIND_APPROACH)
#: one lap of the unit figure-eight x = sin s, y = sin(2s) / 2 (arc length, computed once)
_S = np.linspace(0.0, 2.0 * np.pi, 200_001)
FIGURE8_UNIT_LAP = float(np.trapezoid(np.hypot(np.cos(_S), np.cos(2.0 * _S)), _S))


def wrap(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True)
def wrap_kernel(angle: float) -> float:
    """The angle in [-pi, pi) (numba)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True)
def reference_at(params: FloatArray, t: float) -> tuple[float, float, float, float, float, float]:
    """(x_r, y_r, theta_r, v_r, omega_r, active) of the reference in params at time t."""
    kind = int(params[IDX_KIND])
    d = IDX_DATA
    if kind == KIND_GOAL:
        return params[d], params[d + 1], params[d + 2], 0.0, 0.0, 0.0
    if kind in (KIND_CIRCLE, KIND_FIGURE8):
        cx, cy, size, w, t0 = params[d], params[d + 1], params[d + 2], params[d + 3], params[d + 4]
        on = t >= t0
        s = w * (t - t0) if on else 0.0
        if kind == KIND_CIRCLE:
            xr, yr = cx + size * np.cos(s), cy + size * np.sin(s)
            th = wrap_kernel(s + 0.5 * np.pi)
            if on:
                return xr, yr, th, size * w, w, 1.0
            return xr, yr, th, 0.0, 0.0, 0.0
        dx, dy = size * w * np.cos(s), size * w * np.cos(2.0 * s)
        ddx, ddy = -size * w * w * np.sin(s), -2.0 * size * w * w * np.sin(2.0 * s)
        xr, yr = cx + size * np.sin(s), cy + 0.5 * size * np.sin(2.0 * s)
        th = np.arctan2(dy, dx)
        if on:
            v2 = dx * dx + dy * dy
            return xr, yr, th, np.sqrt(v2), (dx * ddy - dy * ddx) / v2, 1.0
        return xr, yr, th, 0.0, 0.0, 0.0
    # KIND_PATH, KIND_APPROACH: n, then t[n], x[n], y[n], theta[n] (theta unwrapped); an
    # approach then v[n], omega[n]
    n = int(params[d])
    ts = params[d + 1 : d + 1 + n]
    xs = params[d + 1 + n : d + 1 + 2 * n]
    ys = params[d + 1 + 2 * n : d + 1 + 3 * n]
    ths = params[d + 1 + 3 * n : d + 1 + 4 * n]
    held = 1.0 if kind == KIND_APPROACH else 0.0  # an approach is tracked at rest too
    if t < ts[0]:
        return xs[0], ys[0], wrap_kernel(ths[0]), 0.0, 0.0, held
    if t >= ts[n - 1]:
        return xs[n - 1], ys[n - 1], wrap_kernel(ths[n - 1]), 0.0, 0.0, held
    # a time within round-off of a stamp is at the stamp: the cascade's predicted times and the
    # step's own (t_k + j dt against t_(k+j)) then take the same segment (SPEC §6)
    j = int(np.searchsorted(ts, t + STAMP_TIE * max(1.0, abs(t)), "right")) - 1
    j = min(j, n - 2)
    h = ts[j + 1] - ts[j]
    a = (t - ts[j]) / h
    ddx, ddy, dth = xs[j + 1] - xs[j], ys[j + 1] - ys[j], ths[j + 1] - ths[j]
    th = ths[j] + a * dth
    if kind == KIND_APPROACH:  # v[n], omega[n] follow: every output continuous in t
        vs, ws = params[d + 1 + 4 * n : d + 1 + 5 * n], params[d + 1 + 5 * n : d + 1 + 6 * n]
        vr = vs[j] + a * (vs[j + 1] - vs[j])
        return (
            xs[j] + a * ddx,
            ys[j] + a * ddy,
            wrap_kernel(th),
            vr,
            ws[j] + a * (ws[j + 1] - ws[j]),
            1.0,
        )
    speed = np.sqrt(ddx * ddx + ddy * ddy) / h
    if ddx * np.cos(th) + ddy * np.sin(th) < 0.0:
        speed = -speed
    return xs[j] + a * ddx, ys[j] + a * ddy, wrap_kernel(th), speed, dth / h, 1.0


@dataclass(frozen=True)
class Reference:
    """A reference as its kind and data (the tail of the params array)."""

    kind: int
    data: tuple[float, ...]
    label: str

    def encoded(self) -> FloatArray:
        """kind, data: what follows the gains in the params array."""
        return np.asarray((float(self.kind), *self.data), dtype=np.float64)

    def at(self, t: FloatArray | float) -> FloatArray:
        """(..., 6): (x_r, y_r, theta_r, v_r, omega_r, active) at times t."""
        params = np.concatenate([np.zeros(IDX_KIND), self.encoded()])
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.array([reference_at(params, float(ti)) for ti in ts.ravel()])
        return out.reshape(*np.shape(t), 6)

    @property
    def is_goal(self) -> bool:
        """True for a goal pose (no timing)."""
        return self.kind == KIND_GOAL

    @property
    def end_time(self) -> float:
        """The time after which the reference holds its last pose (inf for a periodic one)."""
        if self.kind in SAMPLED_KINDS:
            n = int(self.data[0])
            return float(self.data[n])
        return -math.inf if self.kind == KIND_GOAL else math.inf

    @property
    def target(self) -> Reference | None:
        """The goal the reference ends on: itself for a goal, the last pose of an approach
        (None for a timed reference, which is judged along its way)."""
        if self.kind == KIND_GOAL:
            return self
        if self.kind != KIND_APPROACH:
            return None
        n = int(self.data[0])
        x, y, theta = (self.data[1 + k * n + n - 1] for k in (1, 2, 3))
        return goal(x, y, wrap(theta))


def _finite(name: str, values: ArrayLike) -> tuple[float, ...]:
    out = tuple(float(v) for v in np.ravel(np.asarray(values, dtype=np.float64)))
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(f"{name}: {list(out)} not accepted; give finite numbers")
    return out


def goal(x: float, y: float, theta: float) -> Reference:
    """A goal pose (x, y, theta) in the odometry frame."""
    xg, yg, th = _finite("goal", (x, y, theta))
    return Reference(KIND_GOAL, (xg, yg, wrap(th)), f"goal ({xg:g}, {yg:g}, {th:g})")


def circle(
    radius: float = 1.0,
    speed: float = 0.5,
    center: tuple[float, float] = (0.0, 0.0),
    t0: float = 0.0,
) -> Reference:
    """The circle of ``radius`` about ``center``, anticlockwise at ``speed`` m/s from (R, 0)."""
    r, v, cx, cy, t0 = _finite("circle", (radius, speed, *center, t0))
    if r <= 0 or v <= 0:
        raise ConfigError(f"circle: radius {r:g}, speed {v:g} not accepted; give both > 0")
    return Reference(KIND_CIRCLE, (cx, cy, r, v / r, t0), f"circle r={r:g} m, {v:g} m/s")


def figure_eight(
    size: float = 1.0, speed: float = 0.5, center: tuple[float, float] = (0.0, 0.0), t0: float = 0.0
) -> Reference:
    """x = a sin s, y = (a/2) sin 2s (a = size, m) with s = w (t - t0), w from the mean speed."""
    a, v, cx, cy, t0 = _finite("figure8", (size, speed, *center, t0))
    if a <= 0 or v <= 0:
        raise ConfigError(f"figure8: size {a:g}, speed {v:g} not accepted; give both > 0")
    w = 2.0 * math.pi * v / (a * FIGURE8_UNIT_LAP)
    return Reference(KIND_FIGURE8, (cx, cy, a, w, t0), f"figure-eight a={a:g} m, {v:g} m/s")


def lap_time(ref: Reference) -> float:
    """Seconds per lap of a circle or figure-eight."""
    if ref.kind not in (KIND_CIRCLE, KIND_FIGURE8):
        raise ConfigError(f"reference: {ref.label} has no lap; give a circle or figure-eight")
    return 2.0 * math.pi / ref.data[3]


def sampled_path(
    t: ArrayLike,
    x: ArrayLike,
    y: ArrayLike,
    theta: ArrayLike | None = None,
    now: float | None = None,
) -> Reference:
    """A path through poses at stamps t (strictly increasing), interpolated linearly.

    theta None: the direction of travel of each segment. ``now``: reject a path that ends
    before it (a path in the past).
    """
    ts, xs, ys = (np.asarray(_finite(n, v)) for n, v in (("t", t), ("x", x), ("y", y)))
    if ts.size == 0:
        raise ConfigError("path: empty; give at least 2 poses")
    if ts.size < 2:
        raise ConfigError("path: 1 pose given; give at least 2 poses (or a goal)")
    if not (ts.size == xs.size == ys.size):
        raise ConfigError(f"path: {ts.size} stamps for {xs.size} x, {ys.size} y; give one each")
    steps = np.diff(ts)
    if np.any(steps <= 0):
        j = int(np.argmax(steps <= 0))
        raise ConfigError(
            f"path: stamps go backwards or repeat at pose {j + 1} ({ts[j]:g} s then "
            f"{ts[j + 1]:g} s); give strictly increasing stamps"
        )
    if now is not None and ts[-1] <= now:
        raise ConfigError(
            f"path: ends at {ts[-1]:g} s, before now ({now:g} s); give a path that is not in "
            "the past"
        )
    if theta is None:
        heading = np.arctan2(np.diff(ys), np.diff(xs))
        ths = np.concatenate([heading, heading[-1:]])
    else:
        ths = np.asarray(_finite("theta", theta))
        if ths.size != ts.size:
            raise ConfigError(f"path: {ths.size} headings for {ts.size} stamps; give one each")
    ths = np.unwrap(ths)
    data = (float(ts.size), *ts, *xs, *ys, *ths)
    return Reference(KIND_PATH, data, f"path of {ts.size} poses, {ts[0]:g}..{ts[-1]:g} s")


def timed_by_speed(x: ArrayLike, y: ArrayLike, speed: float, start: float) -> FloatArray:
    """Stamps for poses (x, y) travelled at ``speed`` m/s from ``start`` (s)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"path_speed: {speed!r} not accepted; give a speed > 0 in m/s")
    seg = np.hypot(np.diff(np.asarray(x, float)), np.diff(np.asarray(y, float)))
    return start + np.concatenate([[0.0], np.cumsum(seg)]) / speed


def load_path(path: Path, speed: float | None = None, start: float = 0.0) -> Reference:
    """A path from a CSV file: columns t, x, y[, theta] (or x, y[, theta] timed by speed)."""
    try:
        table = np.atleast_2d(np.loadtxt(path, delimiter=",", ndmin=2, comments="#"))
    except (OSError, ValueError) as err:
        raise ConfigError(f"reference: {str(path)!r} not accepted ({err}); give a CSV") from None
    if speed is not None:
        if table.shape[1] not in (2, 3):
            raise ConfigError(f"reference: {path} has {table.shape[1]} columns; give x, y[, theta]")
        ts = timed_by_speed(table[:, 0], table[:, 1], speed, start)
        return sampled_path(
            ts, table[:, 0], table[:, 1], table[:, 2] if table.shape[1] == 3 else None
        )
    if table.shape[1] not in (3, 4):
        raise ConfigError(f"reference: {path} has {table.shape[1]} columns; give t, x, y[, theta]")
    th = table[:, 3] if table.shape[1] == 4 else None
    return sampled_path(table[:, 0], table[:, 1], table[:, 2], th)


def parse_reference(spec: str) -> Reference:
    """``figure8[,size[,speed]]``, ``circle[,radius[,speed]]`` or a CSV file of the path."""
    name, *rest = [s.strip() for s in spec.split(",")]
    try:
        values = [float(v) for v in rest]
    except ValueError:
        raise ConfigError(
            f"reference: {spec!r} not accepted; give figure8[,size[,speed]], "
            "circle[,radius[,speed]] or a CSV file"
        ) from None
    if name in ("figure8", "circle") and len(values) <= 2:
        full = [*values, *(1.0, 0.5)[len(values) :]]
        make = figure_eight if name == "figure8" else circle
        return make(full[0], full[1])
    if Path(spec).is_file():
        return load_path(Path(spec))
    raise ConfigError(
        f"reference: {spec!r} not accepted; give figure8[,size[,speed]], "
        "circle[,radius[,speed]] or a CSV file (t, x, y[, theta])"
    )


def tracking_error(ref: Reference, t: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Position error (m) and heading error (rad, wrapped) of states x (N, 3) at times t."""
    r = ref.at(np.asarray(t, dtype=np.float64))
    pos = np.hypot(x[:, 0] - r[:, 0], x[:, 1] - r[:, 1])
    head = np.abs((x[:, 2] - r[:, 2] + np.pi) % (2.0 * np.pi) - np.pi)
    return pos, head


def tracking_summary(
    ref: Reference, t: FloatArray, x: FloatArray, pos_tol: float = 0.01, head_tol_deg: float = 1.0
) -> dict[str, float | str | None]:
    """Figures of a run against its reference.

    A goal (or an approach, against the goal it ends on): the final position and heading errors
    and the time from which both stay within the tolerances (None if never). A timed reference:
    the RMS and maximum position error, over the run and after the first lap (circle,
    figure-eight) or after the path's start.
    """
    target = ref.target
    pos, head = tracking_error(target or ref, t, x)
    out: dict[str, float | str | None] = {"reference": ref.label}
    finite = bool(np.all(np.isfinite(pos)))
    if target is not None:
        inside = (pos < pos_tol) & (np.degrees(head) < head_tol_deg)
        outside = np.flatnonzero(~inside)
        settled = (
            None
            if inside.size == 0 or not inside[-1]
            else float(t[outside[-1] + 1])
            if outside.size
            else float(t[0])
        )
        out.update(
            final_position_error=float(pos[-1]),
            final_heading_error_deg=float(np.degrees(head[-1])),
            settled_s=settled,
        )
        return out
    out["rms_position_error"] = float(np.sqrt(np.mean(pos**2))) if finite else math.inf
    out["max_position_error"] = float(np.max(pos)) if finite else math.inf
    if ref.kind in (KIND_CIRCLE, KIND_FIGURE8):
        after = t >= ref.data[4] + lap_time(ref)
        label = "after_first_lap"
    else:
        after = t >= float(ref.data[1])
        label = "after_start"
    if np.any(after):
        tail = pos[after]
        ok = bool(np.all(np.isfinite(tail)))
        out[f"rms_position_error_{label}"] = float(np.sqrt(np.mean(tail**2))) if ok else math.inf
    bad = np.flatnonzero(~np.isfinite(pos) | (np.linalg.norm(x, axis=1) > 1e6))
    out["diverged_at_s"] = float(t[bad[0]]) if bad.size else None
    return out


def goal_pairs(n: int = 10, seed: int = 0) -> list[tuple[FloatArray, tuple[float, float, float]]]:
    """Seeded start poses in [-1, 1]^2 x [-pi, pi) and goals 0.2-3 m away, any heading."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x0 = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)])
        r, a = rng.uniform(0.2, 3.0), rng.uniform(-np.pi, np.pi)
        out.append((x0, (x0[0] + r * np.cos(a), x0[1] + r * np.sin(a), rng.uniform(-np.pi, np.pi))))
    return out
