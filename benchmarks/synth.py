"""Synthetic world speed: seconds per 448² frame on one core, render + texture + JPEG, and its parts.

Run: ``python benchmarks/synth.py [--size 448] [--frames 20]``. Prints the mean over frames of an
action (the expensive part of a take) for supersampling 2 (the default) and 1, and a breakdown.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np
from egotraj_builders.synthetic.world import TakeConfig, sample_take


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=448)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    for ss in (4, 2, 1):
        times, enc = [], []
        for seed in (2, 7):
            take = sample_take(seed, TakeConfig(width=args.size, height=args.size, supersample=ss, threads=1))
            i0 = int(take.actions[0].start_s * take.config.fps)
            take.render_frame(i0)  # warm-up
            for i in range(i0, i0 + args.frames // 2):
                t0 = time.perf_counter()
                fr = take.render_frame(i)
                t1 = time.perf_counter()
                cv2.imencode(".jpg", fr.rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
                t2 = time.perf_counter()
                times.append(t2 - t0)
                enc.append(t2 - t1)
        print(f"{args.size}² {ss} colour sample(s)/pixel: {np.mean(times):.3f} s/frame "
              f"(JPEG {np.mean(enc) * 1e3:.1f} ms), one core")


if __name__ == "__main__":
    main()
