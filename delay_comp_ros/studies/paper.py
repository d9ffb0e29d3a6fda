"""The paper's published figures that our studies are compared with (Tables I and II)."""

from __future__ import annotations

from typing import Any

#: Table I of the paper (published convention for the trajectory L2; MSE in units of 1e-6)
PAPER_TABLE_I: dict[str, dict[str, Any]] = {
    "fixed_point": {"params": None, "train": None, "val": None, "l2_pub": 5.131},
    "fno": {"params": 42211, "train": 0.33, "val": 0.25, "l2_pub": 5.144},
    "deeponet": {"params": 1124824, "train": 3.00, "val": 2.46, "l2_pub": 4.874},
}

#: grid spacings of Table II (1/N of each window)
PAPER_DX = (0.01, 0.005, 0.001, 0.0005)

#: Table II: ms per prediction at each of PAPER_DX (mean over 1,000; fixed point on a laptop
#: CPU, the networks on a GPU)
PAPER_TABLE_II: dict[str, tuple[float, ...]] = {
    "fixed_point": (8.762, 17.735, 97.676, 218.740),
    "fno": (30.850, 29.664, 34.653, 31.093),
    "deeponet": (7.245, 9.704, 10.816, 23.126),
}

#: Table II's speed-up column (fixed point at the finest grid over the network)
PAPER_SPEEDUP = {"fno": 7.04, "deeponet": 9.46}
