"""Generate the frame dataset of ``fno_frame`` (core/neural/frame_dataset.py): p1.npz, p2.npz."""

from __future__ import annotations

import argparse
import sys

from delay_comp_ros.core.neural.frame_dataset import FrameDatasetConfig, generate_and_save


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="data/frame")
    p.add_argument("--loops", default="48,24,48", help="figure8,circle,goal loops")
    p.add_argument("--T", type=float, default=6.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--sample-fraction", type=float, default=0.1)
    a = p.parse_args()
    loops = tuple(int(v) for v in a.loops.split(","))
    cfg = FrameDatasetConfig(
        T=a.T, loops=(loops[0], loops[1], loops[2]), seed=a.seed, sample_fraction=a.sample_fraction
    )
    paths, wall = generate_and_save(cfg, a.out, lambda s: print(s, file=sys.stderr, flush=True))
    print(f"{', '.join(map(str, paths))} in {wall:.1f} s")


if __name__ == "__main__":
    main()
