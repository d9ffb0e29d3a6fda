"""Every numerical default of the stack in one place (the paper's scenario, SPEC §4)."""

from __future__ import annotations

#: control and simulation step, s
DT = 1e-3
#: episode length, s
T = 10.0
#: fixed_point grid spacing (1/N of each window; the paper's Table I value)
DX = 0.01
#: seconds without sane odometry before the predictor node sends a zero command
ODOM_TIMEOUT = 0.5
