"""The compiled prediction on a delay line (core/drift_exact.py), written once for every
system/controller pair.

Not imported as such: ``kernels.instantiate`` runs this text once per pair, as a module of its
own and cached on disk like ``_cascade_kernels.py`` (see kernels.py); the pair is what
``kernels.pair_of`` gives for that module's name. The controller's kappa kernel takes its
parameter array (``LineKernel.ok``).
"""

from typing import Any

import numba
import numpy as np

from delay_comp_ros.core.kernels import pair_of

#: this instance's system one-step map, controller kappa, whether numba caches on disk, and
#: whether kappa takes a parameter array (kappa_fn(x, t, params, out))
step_fn, kappa_fn, CACHE, WITH_PARAMS = pair_of(__name__)


@numba.njit(cache=CACHE)
def on_line(
    x0: Any, k: int, window: Any, js: Any, offsets: Any,
    times: Any, dt: float, tol: float, params: Any, p_out: Any,
) -> None:  # fmt: skip
    """``drift_exact.predict_on_line`` compiled, for arrivals in stamp order on every input."""
    length, m = window.shape
    stamps = js.shape[1]
    value = window[0].copy()
    at = np.zeros(m, dtype=np.int64)  # per input: the first stamp (table index) not yet arrived
    for i in range(m):
        while at[i] < length and js[i, at[i]] < k:
            at[i] += 1
        if at[i] > 0:
            value[i] = window[at[i] - 1, i]
    state, nxt, kap = x0.copy(), np.empty_like(x0), np.zeros(m)
    ev_off = np.empty(stamps * m)
    ev_in = np.empty(stamps * m, np.int64)
    ev_row = np.empty(stamps * m, np.int64)
    found = 0
    for j in range(k, k + length + 1):
        n = 0
        for i in range(m):
            while at[i] < stamps and js[i, at[i]] == j:
                pos = n  # insertion by offset, after equal ones (a stable sort)
                while pos > 0 and ev_off[pos - 1] > offsets[i, at[i]]:
                    ev_off[pos] = ev_off[pos - 1]
                    ev_in[pos] = ev_in[pos - 1]
                    ev_row[pos] = ev_row[pos - 1]
                    pos -= 1
                ev_off[pos], ev_in[pos], ev_row[pos] = offsets[i, at[i]], i, at[i]
                n += 1
                at[i] += 1
        e, start = 0, 0.0
        while True:
            g = e
            while g < n and not ev_off[g] > start + tol:
                g += 1
            for a in range(e, g):
                i, r = ev_in[a], ev_row[a]
                if r == length and np.isnan(p_out[i, 0]):
                    p_out[i] = state
                    found += 1
            for i in range(m):
                newest = -1
                for a in range(e, g):
                    if ev_in[a] == i and ev_row[a] > newest:
                        newest = ev_row[a]
                if newest >= length:
                    kappa_fn(state, times[i, newest], params, kap)
                    value[i] = kap[i]
                elif newest >= 0:
                    value[i] = window[newest, i]
            end = ev_off[g] if g < n else dt
            if end > start:
                step_fn(state, value, end - start, nxt)
                state, nxt = nxt, state
            if g >= n:
                break
            e, start = g, ev_off[g]
        if found == m:
            break
