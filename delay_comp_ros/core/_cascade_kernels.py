"""The compiled cascade kernels, written once for every system/controller pair.

Not imported as such: ``kernels.instantiate`` runs this text once per pair, as a module of its
own, and the pair is what ``kernels.pair_of`` gives for that module's name (see kernels.py).
"""

from typing import Any

import numba
import numpy as np
from numba import prange

from delay_comp_ros.core.actuator_params import (
    actuate_one,
    actuate_poles,
    advance_track,
    in_flight,
    piece_poles,
)
from delay_comp_ros.core.kernels import FUTURE_KAPPA, pair_of

#: this instance's system one-step map, controller kappa, whether numba caches on disk, and
#: whether kappa takes a parameter array (kappa_fn(x, t, params, out))
step_fn, kappa_fn, CACHE, WITH_PARAMS = pair_of(__name__)

if WITH_PARAMS:
    kappa_p = kappa_fn
else:

    @numba.njit(cache=CACHE)
    def kappa_p(x: Any, t: float, params: Any, out: Any) -> None:
        """The 3-argument kappa kernel; params (empty) unused."""
        kappa_fn(x, t, out)


@numba.njit(cache=CACHE)
def cascade(
    x0: Any,
    t0: float,
    hist: Any,
    steps: Any,
    dt: float,
    mode: int,
    p_out: Any,
    traj: Any,
    want_traj: bool,
    params: Any,
) -> None:
    """P_i for i = 1..m from x0 at t0; hist[L + j - d_l] is input l on prediction step j;
    params: what kappa reads (empty for a 3-argument kernel)."""
    m = steps.size
    length = hist.shape[0]
    x = x0.copy()
    u = np.empty(m)
    kap = np.zeros(m)
    if want_traj:
        traj[0] = x
    start = 0
    for i in range(m):
        for j in range(start, steps[i]):
            if i > 0 and mode == FUTURE_KAPPA:
                kappa_p(x, t0 + j * dt, params, kap)
            for ll in range(m):
                if ll < i:
                    u[ll] = kap[ll]
                else:
                    u[ll] = hist[length + j - steps[ll], ll]
            step_fn(x, u, dt, x)
            if want_traj:
                traj[j + 1] = x
        p_out[i] = x
        start = steps[i]


@numba.njit(cache=CACHE)
def limit_command(value: float, previous: float, lim: Any, i: int, dt: float) -> float:
    """core/safety.CommandLimiter's arithmetic for input i: lim[i] = (magnitude, rate)."""
    step = lim[i, 1] * dt
    if step > 0:
        value = min(max(value, previous - step), previous + step)
    if lim[i, 0] > 0:
        value = min(max(value, -lim[i, 0]), lim[i, 0])
    return value


@numba.njit(cache=CACHE)
def cascade_actuated(
    x0: Any, t0: float, hist: Any, steps: Any, dt: float, mode: int, p_out: Any, params: Any,
    lim: Any, k: int, prm: Any, state0: Any, memo: Any, seen: Any, at: Any,
) -> None:  # fmt: skip
    """``cascade`` with every input through the actuator model from its state at step k (prm
    not empty; the commands in flight by ``in_flight``, with its memory memo, seen, at) and the
    future commands through the command limiter (lim not empty)."""
    m = steps.size
    length = hist.shape[0]
    x = x0.copy()
    state = state0.copy()
    prev = hist[length - 1].copy()
    acts = prm.shape[0] > 0
    if acts:
        in_flight(hist, steps, k, state, prm, dt, memo, seen, at)
    applied, first = memo[0], at[2:]
    u = np.empty(m)
    kap = np.zeros(m)
    start = 0
    for i in range(m):
        for j in range(start, steps[i]):
            if i > 0 and mode == FUTURE_KAPPA:
                kappa_p(x, t0 + j * dt, params, kap)
            for ll in range(m):
                if ll < i:
                    c = kap[ll] if mode == FUTURE_KAPPA else 0.0
                    if lim.shape[0] > 0 and mode == FUTURE_KAPPA:
                        c = limit_command(c, prev[ll], lim, ll, dt)
                        prev[ll] = c
                    u[ll] = actuate_one(c, ll, state, prm, dt, True) if acts else c
                elif acts:
                    u[ll] = applied[ll, first[ll] + j]
                else:
                    u[ll] = hist[length + j - steps[ll], ll]
            step_fn(x, u, dt, x)
        p_out[i] = x
        start = steps[i]


@numba.njit(cache=CACHE)
def control_step_actuated(
    x0: Any, hist: Any, steps: Any, delays_s: Any, dt: float, mode: int, p_out: Any, u_out: Any,
    params: Any, lim: Any, k: int, rows: Any, first: int, start: int, prm: Any, state: Any,
    memo: Any, seen: Any, at: Any,
) -> None:  # fmt: skip
    """One whole control step at step k on the dt grid through the actuator model and the
    limiter: the actuator track's state (advanced in place over plant steps start .. k-1 from
    rows, as ``advance_track`` with the grid's one piece), the cascade from it, the commands."""
    t0 = k * dt
    advance_track(
        rows, first, start, k, np.full(1, dt), steps.reshape(1, steps.size), state, prm, dt
    )
    args = (lim, k, prm, state, memo, seen, at)
    cascade_actuated(x0, t0, hist, steps, dt, mode, p_out, params, *args)
    commands(p_out, t0, delays_s, u_out, params)


@numba.njit(cache=CACHE)
def cascade_pieces(
    x0: Any, k: int, hist: Any, steps: Any, seconds: Any, offsets: Any, starts: Any, ends: Any,
    lags: Any, dt: float, mode: int, p_out: Any, params: Any, state0: Any, prm: Any, lim: Any,
) -> None:  # fmt: skip
    """The cascade off the dt grid (core/off_grid.py): the plant step's pieces [starts, ends)
    with lags (pieces, m); a future command of input i is kappa_i where it starts to act.
    prm (rows: inputs) not empty: every piece passes the actuator model from state0; lim not
    empty: the future commands pass the command limiter."""
    m = steps.size
    length = hist.shape[0]
    x = x0.copy()
    state = state0.copy()
    applied = np.empty(m)
    u = np.empty(m)
    kap = np.zeros(m)
    cur_q = np.full(m, k - 1)
    cur_v = hist[length - 1].copy()  # each input's last command (what the limiter limits against)
    poles = piece_poles(prm, starts, ends)  # once, not on every piece of every step
    found = 0
    for j in range(length):
        for pc in range(starts.size):
            for i in range(m):
                if offsets[i] > 0.0 and starts[pc] == offsets[i] and steps[i] - 1 == j:
                    p_out[i] = x
                    found += 1
            for i in range(m):
                q = k + j - lags[pc, i]
                if q < k:
                    u[i] = hist[length - (k - q), i]
                    continue
                if q != cur_q[i]:
                    last = cur_v[i]
                    cur_v[i] = 0.0
                    if mode == FUTURE_KAPPA:
                        kappa_p(x, q * dt + seconds[i], params, kap)
                        cur_v[i] = kap[i]
                        if lim.shape[0] > 0:
                            cur_v[i] = limit_command(cur_v[i], last, lim, i, dt)
                    cur_q[i] = q
                u[i] = cur_v[i]
            h = ends[pc] - starts[pc]
            if prm.shape[0] > 0:
                actuate_poles(u, state, prm, h, poles[pc], applied)
                step_fn(x, applied, h, x)
            else:
                step_fn(x, u, h, x)
        for i in range(m):
            if offsets[i] == 0.0 and steps[i] - 1 == j:
                p_out[i] = x
                found += 1
        if found >= m:
            break


@numba.njit(cache=CACHE)
def commands(p: Any, t0: float, delays_s: Any, u_out: Any, params: Any) -> None:
    """u_i = kappa_i(P_i, t0 + D_i)."""
    m = delays_s.size
    kap = np.empty(m)
    for i in range(m):
        kappa_p(p[i], t0 + delays_s[i], params, kap)
        u_out[i] = kap[i]


@numba.njit(cache=CACHE)
def control_step_pieces(
    x0: Any, k: int, hist: Any, steps: Any, seconds: Any, offsets: Any, starts: Any, ends: Any,
    lags: Any, dt: float, mode: int, p_out: Any, u_out: Any, params: Any, lim: Any, rows: Any,
    first: int, start: int, pieces_h: Any, state: Any, prm: Any,
) -> None:  # fmt: skip
    """One whole control step at step k off the dt grid: the actuator track's state (prm not
    empty: advanced in place over plant steps start .. k-1 from rows, as ``advance_track`` on
    the pieces), ``cascade_pieces`` from it, the commands u_i = kappa_i(P_i, t_k + D_i)."""
    if prm.shape[0] > 0:
        advance_track(rows, first, start, k, pieces_h, lags, state, prm, dt)
    args = (steps, seconds, offsets, starts, ends, lags, dt, mode, p_out, params, state, prm, lim)
    cascade_pieces(x0, k, hist, *args)
    commands(p_out, k * dt, seconds, u_out, params)


@numba.njit(cache=CACHE)
def control_step(
    x0: Any,
    t0: float,
    hist: Any,
    steps: Any,
    delays_s: Any,
    dt: float,
    mode: int,
    p_out: Any,
    u_out: Any,
    params: Any,
) -> None:
    """One whole control step: the cascade, then the commands."""
    dummy = np.empty((1, x0.size))
    cascade(x0, t0, hist, steps, dt, mode, p_out, dummy, False, params)
    commands(p_out, t0, delays_s, u_out, params)


@numba.njit(cache=CACHE, parallel=True)
def closed_loop(
    x0: Any,
    u_init: Any,
    noise: Any,
    steps: Any,
    delays_s: Any,
    plant_steps: Any,
    dt: float,
    mode: int,
    xs: Any,
    us: Any,
    applied: Any,
    ps: Any,
    params: Any,
) -> None:
    """B closed loops of N steps under the compiled predictor (kappa reading params).

    x0 (B, n); u_init (B, L, m) initial histories, L >= the longest delay of either the predictor
    (steps, delays_s) or the plant (plant_steps, which may differ: a delay mismatch);
    noise (B, N, n) state-derivative disturbance (zeros for none). Outputs: xs (B, N+1, n),
    us (B, N, m) commands computed, applied (B, N, m), ps (B, N, m, n) predictions.
    """
    n_traj, n_steps = noise.shape[0], noise.shape[1]
    length, m = u_init.shape[1], u_init.shape[2]
    lead = length - steps[m - 1]
    for b in prange(n_traj):
        hist = np.empty((length + n_steps, m))
        hist[:length] = u_init[b]
        x = x0[b].copy()
        xs[b, 0] = x
        ua = np.empty(m)
        dummy = np.empty((1, x.size))
        for k in range(n_steps):
            t = k * dt
            cascade(
                x,
                t,
                hist[k + lead : k + length],
                steps,
                dt,
                mode,
                ps[b, k],
                dummy,
                False,
                params,
            )
            commands(ps[b, k], t, delays_s, us[b, k], params)
            hist[k + length] = us[b, k]
            for ll in range(m):
                ua[ll] = hist[k + length - plant_steps[ll], ll]
            applied[b, k] = ua
            step_fn(x, ua, dt, x)
            for j in range(x.size):
                x[j] += noise[b, k, j] * dt
            xs[b, k + 1] = x


@numba.njit(cache=CACHE, parallel=True)
def pairs(
    xs: Any,
    us: Any,
    hist0: Any,
    traj: Any,
    step: Any,
    steps: Any,
    dt: float,
    mode: int,
    nx: int,
    q_out: Any,
    f_out: Any,
    p_out: Any,
    average: bool,
    avg_w: Any,
    avg_span: Any,
    params: Any,
) -> None:
    """Operator samples of a dataset for every (traj[r], step[r]) and every window i: the exact
    cascade from the loop's state and commands (core/neural/dataset.py describes the arrays).

    q_out (m, S, n); f_out (m, S, nx, m) (channels i..m-1 used); p_out (m, S, nx, n);
    average: inputs by cell average with weights avg_w (m, nx, W) over the window's steps
    avg_span[i, g, 0] .. avg_span[i, g, 1] - 1 (relative to lo), else by point sampling.
    """
    m, length, n = steps.size, hist0.shape[0], xs.shape[2]
    for r in prange(traj.size):
        b, k = traj[r], step[r]
        hist = np.empty((length, m))
        for row in range(length):
            src = k - length + row
            for ll in range(m):
                hist[row, ll] = us[b, src, ll] if src >= 0 else hist0[row + k, ll]
        path = np.empty((length + 1, n))
        p = np.empty((m, n))
        cascade(xs[b, k].copy(), k * dt, hist, steps, dt, mode, p, path, True, params)
        lo = 0
        for i in range(m):
            hi = steps[i]
            for j in range(n):
                q_out[i, r, j] = path[lo, j]
            for g in range(nx):
                pos = lo + (hi - lo) * (g / (nx - 1))
                left = min(max(int(np.floor(pos + 1e-9)), lo), max(hi - 1, lo))
                a = pos - left
                for j in range(n):
                    p_out[i, r, g, j] = (1.0 - a) * path[left, j] + a * path[left + 1, j]
                for ll in range(i, m):
                    if average:
                        acc = 0.0
                        for j in range(avg_span[i, g, 0], avg_span[i, g, 1]):
                            acc += avg_w[i, g, j] * hist[length + lo + j - steps[ll], ll]
                        f_out[i, r, g, ll] = acc
                    else:
                        f_out[i, r, g, ll] = hist[length + left - steps[ll], ll]
            lo = hi


@numba.njit(cache=CACHE)
def control_batch(
    x0: Any,
    t0: Any,
    hist: Any,
    lengths: Any,
    steps: Any,
    delays_s: Any,
    dt: Any,
    modes: Any,
    p_out: Any,
    u_out: Any,
    params: Any,
    params_at: Any,
) -> None:
    """``control_step`` for R robots in one call, robot r with its own arithmetic: from x0[r] at
    t0[r], its history the last lengths[r] rows of hist[r] (R, L, m), its delays steps[r] and
    delays_s[r], step dt[r] and mode modes[r]; kappa reads params[params_at[r]:params_at[r + 1]].
    Outputs p_out (R, m, n), u_out (R, m)."""
    width = hist.shape[1]
    for r in range(x0.shape[0]):
        control_step(
            x0[r],
            t0[r],
            hist[r, width - lengths[r] :],
            steps[r],
            delays_s[r],
            dt[r],
            modes[r],
            p_out[r],
            u_out[r],
            params[params_at[r] : params_at[r + 1]],
        )
