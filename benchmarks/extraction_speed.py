"""Extraction speed: per-stage seconds per frame, and the pipeline's overhead over its raw stage calls.

The overhead is (wall time of ``extract``) / (sum of the stage timings it records); the target is
<= 1.15x. Run: ``python benchmarks/extraction_speed.py [--size 448] [--clips 3] [--cameras given] [--override JSON]`` (one core;
``given``: the synthetic truth's camera poses, as from Aria MPS, so the depth calibration also measures the
support plane's metric distance photometrically).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from egotraj_builders.clip_dir import read_clip
from egotraj_builders.config import load_config
from egotraj_builders.pipeline import extract
from egotraj_builders.synthetic.clip_layout import write_clip
from egotraj_builders.synthetic.world import TakeConfig


def main() -> None:
    import open3d as o3d

    o3d.utility.set_max_threads(1)  # one core, and deterministic (threaded reductions are not)
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=448)
    ap.add_argument("--clips", type=int, default=3)
    ap.add_argument("--preset", default="egotraj")
    ap.add_argument("--cameras", choices=("registration", "given"), default="registration")
    ap.add_argument("--override", type=json.loads, default={}, help='pipeline overrides, JSON: \'{"motion": '
                    '{"backend": "tracks", "params": {"pose_polish_ratio": null}}}\'')
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="egotraj-speed-"))
    stages: dict[str, list[float]] = {}
    walls, sums, frames = [], [], 0
    for seed in range(args.clips):
        d = work / f"clip{seed}"
        write_clip(d, 100 + seed, TakeConfig(width=args.size, height=args.size), progress=False)
        clip = read_clip(d)
        over = dict(args.override)
        if args.cameras == "given":
            clip = replace(clip, T_world_camera=np.asarray(json.loads((d / "ground_truth.json").read_text())["camera_poses"]))
            over["camera"] = {"backend": "given"}
        t0 = time.perf_counter()
        res = extract(clip, load_config(args.preset, over))
        walls.append(time.perf_counter() - t0)
        sums.append(sum(res.timings.values()))
        frames += clip.n_frames
        for k, v in res.timings.items():
            stages.setdefault(k, []).append(v)
    print(f"{args.clips} clips, {frames} frames at {args.size}², preset {args.preset}"
          f"{' + ' + json.dumps(args.override) if args.override else ''}, cameras {args.cameras}, one core")
    for k, v in stages.items():
        print(f"  {k:<10}{sum(v) / frames:8.3f} s/frame")
    print(f"  {'total':<10}{sum(walls) / frames:8.3f} s/frame")
    print(f"pipeline overhead over raw stage calls: {np.sum(walls) / np.sum(sums):.3f}x")


if __name__ == "__main__":
    main()
