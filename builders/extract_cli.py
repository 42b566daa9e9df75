"""``egotraj extract CLIP_DIR``: one clip directory -> a trajectory JSON (first-frame camera, metres)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def add_args(p: argparse.ArgumentParser) -> None:
    """The subcommand's arguments."""
    p.add_argument("clip_dir", type=Path, help="clip directory (rgb/, depth/, intrinsics.json, mask.png, meta.json)")
    p.add_argument("--out", type=Path, default=None, help="output JSON (default: CLIP_DIR/trajectory.json)")
    p.add_argument("--preset", default="egotraj", choices=("egotraj", "paper", "release"),
                   help="registration parameters: ours (default), the paper's, or the official release's")
    p.add_argument("--object", default=None, help="the manipulated object's name (else meta.json 'object')")
    p.add_argument("--camera-poses", type=Path, default=None,
                   help="known camera poses, JSON (T, 4, 4) T_first_from_t: skips registration")
    p.add_argument("--backends", type=Path, default=None, help="YAML overriding stage backends and parameters")


def _auto_overrides(clip) -> dict:
    """The backends that ``egotraj extract``'s inputs call for.

    Backends the inputs call for: no mask -> GrabCut (a box) or Grounded-SAM, no depth -> Depth Anything,
    camera poses -> given, object poses -> the motion from them.
    """
    over: dict = {}
    if clip.mask is None:
        over["segment"] = {"backend": "grabcut" if clip.box is not None else "grounded_sam"}
    if clip.depth is None:
        over["depth"] = {"backend": "depth_anything"}
    if clip.camera_poses is not None:
        over["camera"] = {"backend": "given"}
    if clip.object_poses is not None:
        over.update(track={"backend": "none"}, motion={"backend": "given"}, calibrate={"backend": "none"},
                    curate={"drop_out_of_frame": False})
    return over


def run(args: argparse.Namespace) -> int:
    """Read the clip, choose backends, extract, write the JSON (exit 4 when curation drops the clip)."""
    from dataclasses import replace

    import open3d as o3d
    from egotraj_builders.clip_dir import read_clip
    from egotraj_builders.config import load_config, read_overrides
    from egotraj_builders.model_refs import with_env_defaults
    from egotraj_builders.pipeline import extract
    from egotraj_builders.records import backends_used

    o3d.utility.set_max_threads(1)  # deterministic results (threaded reductions are not)
    clip = read_clip(args.clip_dir, camera_poses=args.camera_poses)
    if args.object:
        clip = replace(clip, object_name=args.object)
    over = _auto_overrides(clip)
    if args.backends:
        over.update(read_overrides(args.backends))
    over = with_env_defaults(over)
    cfg = load_config(args.preset, over)
    res = extract(clip, cfg)
    out = args.out or args.clip_dir / "trajectory.json"
    if res.dropped is not None:
        stale = " (removed the stale output of an earlier run)" if out.exists() else ""
        out.unlink(missing_ok=True)
        print(f"egotraj extract: {args.clip_dir}: dropped at stage '{res.dropped.stage}': {res.dropped.reason}; "
              f"no trajectory written{stale}", file=sys.stderr)
        return 4
    doc = res.to_json()
    doc.update(preset=args.preset, backends=backends_used(cfg, res.quality), params_hash=cfg.params_hash(),
               timings_s=res.timings)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, out)
    print(f"wrote {out} ({len(doc['frames'])} steps)")
    return 0
