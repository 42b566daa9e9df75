"""Extraction accuracy against the synthetic world's exact ground truth.

Runs the pipeline (oracle mask, oracle depth, built-in LK tracker) on synthetic 448² clips and prints,
mean over clips: position ADE / FDE (cm), rotation GD (degrees), camera rotation (degrees) and
translation (cm) error, for exact depth and for monocular-like depth noise at 2 %, with given camera
poses (isolates the object's motion) and with registration (end to end), plus seconds per frame.

Run: ``python benchmarks/extraction_accuracy.py [--clips 6] [--size 448] [--preset egotraj]``.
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

from egotraj_data import geometry as G


def errors(res, gt) -> dict:
    d = np.linalg.norm(res.positions - np.asarray(gt["positions"]), axis=1)
    gd = G.geodesic_angle(G.rotvec_to_matrix(res.rotvecs), G.rotvec_to_matrix(np.asarray(gt["rotvecs"])))
    cp = np.asarray(gt["camera_poses"])
    ct = np.linalg.norm(res.camera_poses[:, :3, 3] - cp[:, :3, 3], axis=1)
    cr = G.geodesic_angle(res.camera_poses[:, :3, :3], cp[:, :3, :3])
    return {"ade_cm": 100 * d.mean(), "fde_cm": 100 * d[-1], "gd_deg": np.degrees(gd.mean()),
            "cam_rot_deg": np.degrees(cr.mean()), "cam_trans_cm": 100 * ct.mean()}


def main() -> None:
    import open3d as o3d

    o3d.utility.set_max_threads(1)  # one core, and deterministic (threaded reductions are not)
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--size", type=int, default=448)
    ap.add_argument("--preset", default="egotraj")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="egotraj-acc-"))
    rows: dict[tuple, list] = {}
    for seed in range(args.clips):
        d = work / f"clip{seed}"
        if not (d / "ground_truth.json").exists():
            write_clip(d, seed, TakeConfig(width=args.size, height=args.size), progress=False)
        gt = json.loads((d / "ground_truth.json").read_text())
        for noise in (0.0, 0.02):
            for mode in ("given", "registration"):
                clip = read_clip(d)
                over = {"depth": {"backend": "oracle", "params": {"noise_level": noise, "seed": seed}}}
                if mode == "given":
                    clip = replace(clip, T_world_camera=np.asarray(gt["camera_poses"]))
                    over["camera"] = {"backend": "given"}
                t0 = time.perf_counter()
                res = extract(clip, load_config(args.preset, over))
                spf = (time.perf_counter() - t0) / clip.n_frames
                if res.positions is None:
                    rows.setdefault((noise, mode), []).append(None)
                    continue
                rows.setdefault((noise, mode), []).append({**errors(res, gt), "s_per_frame": spf,
                                                           "verb": gt["verb"], "dropped": res.dropped is not None})
    print(f"{args.clips} clips at {args.size}², preset {args.preset}, one core; mean over clips")
    print("means over the clips that curation keeps; 'dropped' = clips curation rejects (with the reason in "
          "failures.jsonl when building)")
    print(f"{'depth':<10}{'cameras':<14}{'ADE cm':>8}{'FDE cm':>8}{'GD deg':>8}{'cam deg':>9}{'cam cm':>8}"
          f"{'s/frame':>9}{'dropped':>8}")
    out = {}
    for (noise, mode), rs in sorted(rows.items()):
        ok = [r for r in rs if r and not r["dropped"]]
        mean = {k: float(np.mean([r[k] for r in ok])) for k in ok[0] if k not in ("verb", "dropped")}
        depth = "exact" if noise == 0 else f"noisy {noise:.0%}"
        print(f"{depth:<10}{mode:<14}{mean['ade_cm']:8.2f}{mean['fde_cm']:8.2f}{mean['gd_deg']:8.2f}"
              f"{mean['cam_rot_deg']:9.2f}{mean['cam_trans_cm']:8.2f}{mean['s_per_frame']:9.2f}{len(rs) - len(ok):8d}")
        out[f"{depth}/{mode}"] = {"mean": mean, "clips": rs}
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
