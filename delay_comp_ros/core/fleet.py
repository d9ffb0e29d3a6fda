"""Many robots' exact control steps in one compiled call: the fleet predictor's batch.

Each robot keeps its own ``PredictorFeedback`` (delays, controller, history, limits, realised
errors). Its predictor is a ``FleetMember``: before the robots' steps, ``FleetBatch`` runs the
compiled cascade and commands of every robot due (``control_batch``, per robot the arithmetic of
``control_step``) and offers each robot its command; the robot's step then takes it when it asks
for exactly those inputs (same step, state and history window), and else computes its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from delay_comp_ros.core import kernels
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.predictors import ExactPredictor, Prediction, Predictor
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.types import FloatArray


def batchable(predictor: Predictor) -> bool:
    """Whether the batch can compute this predictor's steps: the compiled exact cascade (or the
    published variant) on the dt grid, without an actuator model (and, step by step, while it
    predicts through no command limiter: ``FleetMember.batched``)."""
    return (
        isinstance(predictor, ExactPredictor)
        and predictor.compiled
        and predictor.delays.on_grid
        and predictor.actuators is None
    )


@dataclass
class Offer:
    """A command computed in the batch for step k from state x and the history window."""

    k: int
    x: FloatArray
    window: FloatArray
    u: FloatArray
    p: FloatArray


class FleetMember(Predictor):
    """One robot's exact predictor in a fleet: hands over the command the batch computed for
    it, or computes its own (``inner``) when the step asks for other inputs."""

    def __init__(self, inner: ExactPredictor) -> None:
        super().__init__(inner.system, inner.controller, inner.delays)
        self.inner = inner
        self.name = inner.name
        step_fn, kappa_fn = inner.system.step_kernel, inner.controller.kappa_kernel
        assert step_fn is not None and kappa_fn is not None  # batchable(inner)
        self.kernels = kernels.build(step_fn, kappa_fn)  # the inner predictor's, cached
        self.offer: Offer | None = None
        self.taken = 0  # steps that took the batch's command
        self._fixed: tuple[Delays, tuple[int, ...], tuple[float, ...], float, int] | None = None

    @property
    def fixed(self) -> tuple[Delays, tuple[int, ...], tuple[float, ...], float, int]:
        """What the batch passes for it that changes only with its delays: (the delays, d_i,
        D_i, dt, the cascade's mode), kept until the inner predictor's delays change."""
        delays = self.inner.delays
        if self._fixed is None or self._fixed[0] is not delays:
            steps, seconds = tuple(delays.steps), tuple(delays.seconds)
            self._fixed = (delays, steps, seconds, delays.dt, self.inner.mode)
        return self._fixed

    @property
    def batched(self) -> bool:
        """Whether the batch computes its steps now: not while the inner predictor predicts
        the future commands through a command limiter (its own cascade does that)."""
        return self.inner.known_limits is None

    def limit_commands(self, limits: CommandLimits | None) -> None:
        """The inner predictor's (the loop's command limiter)."""
        self.inner.limit_commands(limits)

    def retarget(self, delays: Delays) -> None:
        """Both at the new delays; an offer made at the old ones is dropped."""
        self.inner.retarget(delays)
        super().retarget(delays)
        self.offer = None

    def reset(self) -> None:
        self.inner.reset()
        self.offer = None

    def warmup(self) -> None:
        """The inner predictor's, and the batch kernel compiled or loaded (so that the first
        batch is not slow)."""
        self.inner.warmup()
        window = np.zeros((self.delays.max_steps, self.system.m))
        control_batch([self], [(np.zeros(self.system.n), 0, window)])

    def predict(
        self, x: FloatArray, k: int, history: CommandHistory, windows: bool = False
    ) -> Prediction:
        return self.inner.predict(x, k, history, windows)

    def control(
        self, x: FloatArray, k: int, history: CommandHistory
    ) -> tuple[FloatArray, Prediction]:
        offer, self.offer = self.offer, None
        if (
            offer is not None
            and self.batched  # told of a command limiter since the offer: its own cascade
            and offer.k == k
            and history.next_step == k
            and same(offer.x, x)
            and same(offer.window, history.window(k))
        ):
            self.taken += 1
            return offer.u, Prediction(offer.p)
        return self.inner.control(x, k, history)


def same(a: FloatArray, b: FloatArray) -> bool:
    """Whether two arrays hold the same float64 numbers bit for bit, in the same shape (a -0.0
    against 0.0 counts as different: the step then computes its own command, the same one)."""
    return bool(a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes())


@dataclass
class _Row:
    member: FleetMember
    x: FloatArray
    k: int
    window: FloatArray


class FleetBatch:
    """The robots due on one tick: ``add`` each, then ``run`` computes them all (one compiled
    call per system/controller pair) and makes each member its offer."""

    def __init__(self) -> None:
        self.rows: list[_Row] = []

    def add(self, member: FleetMember, x: FloatArray, k: int, history: CommandHistory) -> bool:
        """Robot ``member`` is due at step k from state x; False (not added) when its history
        does not end at step k (a missed step: its own step fills the gap first) or when it
        predicts through a command limiter."""
        if history.next_step != k or not member.batched:
            return False
        window = history.window(k).copy()
        self.rows.append(_Row(member, np.array(x, dtype=np.float64), k, window))
        return True

    def run(self) -> int:
        """Compute every robot added, make the offers, start a new batch; robots computed."""
        groups: dict[int, list[_Row]] = {}
        for row in self.rows:
            groups.setdefault(id(row.member.kernels), []).append(row)
        for rows in groups.values():
            u, p = control_batch([r.member for r in rows], [(r.x, r.k, r.window) for r in rows])
            for i, row in enumerate(rows):
                row.member.offer = Offer(row.k, row.x, row.window, u[i], p[i])
        done = len(self.rows)
        self.rows = []
        return done


def control_batch(
    members: list[FleetMember], inputs: list[tuple[FloatArray, int, FloatArray]]
) -> tuple[FloatArray, FloatArray]:
    """u (R, m) and P (R, m, n) of R robots sharing one kernel pair, robot r from (x, k, its
    history window (d_m, m)): the arithmetic of its own compiled control step."""
    first = members[0]
    if any(member.kernels is not first.kernels for member in members):
        raise ValueError("members: robots of other kernel pairs not accepted; give one pair")
    m, n, count = first.system.m, first.system.n, len(members)
    fixed = [member.fixed for member in members]
    windows = [window for _, _, window in inputs]
    lengths = np.array([window.shape[0] for window in windows], dtype=np.int64)
    width = int(lengths.max())
    if (lengths == width).all():
        hist = np.array(windows, dtype=np.float64).reshape(count, width, m)
    else:
        hist = np.zeros((count, width, m))
        for r, window in enumerate(windows):
            hist[r, width - window.shape[0] :] = window
    steps = np.array([f[1] for f in fixed], dtype=np.int64).reshape(count, m)
    delays_s = np.array([f[2] for f in fixed], dtype=np.float64).reshape(count, m)
    dt = np.array([f[3] for f in fixed], dtype=np.float64)
    t0 = np.array([k * f[3] for (_, k, _), f in zip(inputs, fixed, strict=True)])
    modes = np.array([f[4] for f in fixed], dtype=np.int64)
    xs = np.array([x for x, _, _ in inputs], dtype=np.float64).reshape(count, n)
    params = [
        np.asarray(kernels.params_of(member.inner.controller), dtype=np.float64)
        for member in members
    ]
    params_at = np.zeros(count + 1, dtype=np.int64)
    params_at[1:] = np.cumsum([p.size for p in params])
    flat = np.concatenate(params) if params_at[-1] else np.empty(0)
    p_out, u_out = np.empty((count, m, n)), np.empty((count, m))
    args = (lengths, steps, delays_s, dt, modes, p_out, u_out, flat, params_at)
    first.kernels.control_batch(xs, t0, hist, *args)
    return u_out, p_out
