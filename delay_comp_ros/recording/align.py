"""Step times of the recorded commands, status rows and predictions; the inputs m of a bag."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.series import YAW, Series, wrap_angle

#: command fields read when neither predictions nor status rows tell m (u_1, u_2 always)
MIN_CMD_FIELDS = 2

#: how much later than a command its odometry may be received (the two arrive by different
#: readers, so a command can be stamped a little before the odometry it answers)
RECEIVE_SKEW_NS = 5_000_000


#: a command received this long after the latest odometry answers none (a watchdog's command)
STALE_CMD_NS = 250_000_000


def input_count(preds: int, labels: Sequence[str], commands: FloatArray) -> int:
    """m of a recording: its prediction topics, else the e_i of its status rows, else the
    command fields in use (at least u_1, u_2; ``commands`` holds every field of CMD_FIELDS)."""
    if preds:
        return preds
    live = sum(1 for c in labels if c.startswith("e_"))
    if live:
        return live
    used = np.nonzero(np.any(commands != 0.0, axis=0))[0] if commands.size else np.zeros(0)
    return max(MIN_CMD_FIELDS, int(used[-1]) + 1 if used.size else 0)


def status_series(rows: list[list[float]], log_ns: NDArray[np.int64]) -> Series:
    """Status rows (of any lengths, NaN-padded) with their t column as the sample times."""
    width = max((len(r) for r in rows), default=0)
    values = np.full((len(rows), width), np.nan)
    for j, r in enumerate(rows):
        values[j, : len(r)] = r
    t = values[:, 0] if width else np.zeros(len(rows))
    return Series(t, values, log_ns)


def align_commands(
    c: FloatArray, log_ns: NDArray[np.int64], odom: Series, status: Series
) -> tuple[Series, str]:
    """Step times of the commands: their stamps, else the status rows, else the odometry.

    With as many status rows as commands (no command outside a step), the i-th row is the i-th
    command's: the logger may take the two topics in either order under load. Otherwise the
    predictor publishes a step's command, then its status row, from one process, so they
    reach the logger in that order: a status row belongs to the last command received before it
    (and after the previous row). Without status rows, each command belongs to the latest
    odometry received before it, moved on to the next step when that one is taken and the next
    odometry arrived within RECEIVE_SKEW_NS. A command that belongs to no step (a watchdog's
    zero command, or one received more than STALE_CMD_NS after the odometry) gets t = NaN.
    """
    if c.shape[0] and np.all(np.isfinite(c[:, 0])):
        return Series(c[:, 0], c[:, 1:], log_ns), "stamp"
    n = c.shape[0]
    if n and status.t.shape[0] == n:  # one row per command: paired in order, whatever the
        return Series(status.t.copy(), c[:, 1:], log_ns), "status rows"  # interleaving
    if n and status.t.shape[0]:
        t = np.full(n, np.nan)
        row = np.searchsorted(status.log_ns, log_ns, side="left")
        last = {int(r): i for i, r in enumerate(row.tolist()) if r < status.t.shape[0]}
        for r, i in last.items():
            t[i] = status.t[r]
        return Series(t, c[:, 1:], log_ns), "status rows"
    t = np.full(n, np.nan)
    logs = odom.log_ns
    taken = -1
    for i, lc in enumerate(log_ns.tolist()):
        j = int(np.searchsorted(logs, lc, side="right")) - 1
        if j <= taken:
            nxt = taken + 1
            j = nxt if nxt < logs.size and logs[nxt] - lc <= RECEIVE_SKEW_NS else -1
        elif lc - logs[j] > STALE_CMD_NS:
            j = -1
        if j >= 0:
            t[i], taken = odom.t[j], j
    return Series(t, c[:, 1:], log_ns), "receive time"


def prediction_series(p: FloatArray, log_ns: NDArray[np.int64], odom: Series) -> Series:
    """P_i with its yaw unwrapped to the branch of the true yaw at the predicted time."""
    values = p[:, 1:].copy()
    if values.shape[0] and odom.t.shape[0]:
        ref = np.interp(p[:, 0], odom.t, odom.values[:, YAW])
        values[:, YAW] = ref + wrap_angle(values[:, YAW] - ref)
    return Series(p[:, 0], values, log_ns)
