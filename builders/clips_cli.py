"""``egotraj clips`` (every window a build would process, as clip directories) and ``egotraj precompute``.

``clips`` runs the readers and the first stages (description, object, localisation) only, and writes each
window in the clip-directory contract of ``egotraj extract``: upright undistorted frames (lossless PNG), the
intrinsics, ``meta.json`` (key, take, description, object, times), ``frames.json``, ``camera_poses.json`` and
``object_poses.json`` where the raw data has poses, ``mask.png`` where it has masks. Then
``egotraj extract DIR --camera-poses DIR/camera_poses.json`` reproduces the build's trajectory for that key
(with the same model backends).

``precompute`` runs the model stages (depth, segmentation, localisation) once, typically on a GPU machine,
and writes their outputs (``egotraj_builders.stages.precomputed`` layout) for ``egotraj build --precomputed DIR``
on CPUs later.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tqdm import tqdm


def _tasks(args: argparse.Namespace, cfg):
    """``(source, reader, task, pipeline config)`` for every task of the requested sources, configs checked first."""
    from egotraj_builders.build import make_reader, pipeline_config, preflight
    from egotraj_builders.dataset_cli import source_roots

    plans = []
    for source, root in source_roots(args).items():
        reader = make_reader(source, str(root), cfg.readers.get(source))
        tasks = [t for ts in reader._split_generators().values() for t in ts]
        if args.key:
            tasks = [t for t in tasks if t.key in args.key]
        configs = {}
        for sidecar in sorted({bool(t.sidecar) for t in tasks} or {False}):  # checked even without tasks
            configs[sidecar] = pipeline_config(cfg, reader, sidecar)
            preflight(configs[sidecar], source)
        plans += [(source, reader, t, configs[bool(t.sidecar)]) for t in tasks]
    return plans


def _localized(reader, task, pcfg):
    """The task's clip after the first stages, and their result (``dropped`` when the object is not rigid)."""
    from egotraj_builders.build import attach_truth
    from egotraj_builders.pipeline import localize

    clip = reader.load_clip(task)
    if task.sidecar and any(sc.backend == "oracle" for sc in pcfg.stages().values()):
        clip = attach_truth(clip, task, reader)
    return localize(clip, pcfg)


def _source_and_out(p: argparse.ArgumentParser, out_help: str) -> None:
    from egotraj_builders.dataset_cli import add_source_args

    add_source_args(p)
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--key", action="append", default=None, help="only these sample keys (repeatable)")


def add_args(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj clips``."""
    _source_and_out(p, "directory for one clip directory per sample key")
    p.add_argument("--jpeg", action="store_true", help="JPEG frames instead of lossless PNG")


def run(args: argparse.Namespace) -> int:
    """Write the clip directories; report what was written and what the first stages dropped."""
    from egotraj_builders.clip_dir import write_clip_dir
    from egotraj_builders.dataset_cli import build_config

    written, dropped = 0, 0
    for source, reader, task, pcfg in tqdm(_tasks(args, build_config(args)), desc="clips", unit="clip"):
        clip, res = _localized(reader, task, pcfg)
        if res.dropped is not None:
            print(f"{task.key}: dropped at '{res.dropped.stage}': {res.dropped.reason}")
            dropped += 1
            continue
        write_clip_dir(args.out / task.key, clip, {"source": source, "split": task.split, "description": res.description},
                       image_format="jpg" if args.jpeg else "png")
        written += 1
    print(f"wrote {written} clip directories to {args.out} ({dropped} dropped by the first stages)")
    return 0


def add_precompute_args(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj precompute``."""
    _source_and_out(p, "directory for depth/, masks/, spans/")
    p.add_argument("--stages", default="localize,segment,depth", help="which outputs to write (comma-separated)")


def run_precompute(args: argparse.Namespace) -> int:
    """Run the model stages per task and write their outputs (existing depth frames are kept)."""
    from egotraj_builders.dataset_cli import build_config
    from egotraj_builders.images import depth_png_bytes, png_bytes
    from egotraj_builders.registry import DEPTH, SEGMENT

    stages = set(args.stages.split(","))
    unknown = stages - {"localize", "segment", "depth"}
    if unknown:
        raise ValueError(f"--stages: unknown {sorted(unknown)}; choose from localize, segment, depth")
    for _, reader, task, pcfg in tqdm(_tasks(args, build_config(args)), desc="precompute", unit="clip"):
        clip, res = _localized(reader, task, pcfg)
        if res.dropped is not None:
            continue
        if "localize" in stages:
            _write(args.out / "spans" / f"{task.key}.json", json.dumps(
                {"start_s": float(clip.times[0]), "end_s": float(clip.times[-1]), "description": res.description}).encode())
        if "segment" in stages:
            seg = SEGMENT.create(pcfg.segment.backend, pcfg.segment.params).segment(clip, res.object_name)
            _write(args.out / "masks" / f"{task.key}.png", png_bytes(seg.mask.astype("uint8") * 255))
            _write(args.out / "masks" / f"{task.key}.json", json.dumps(
                {"frame": int(clip.frames[0]), "score": seg.score, "box": seg.box}).encode())
        if "depth" in stages:
            folder = args.out / "depth" / str(clip.take)
            todo = [k for k, i in enumerate(clip.frames) if not (folder / f"{int(i):06d}.png").exists()]
            if todo:
                depth = DEPTH.create(pcfg.depth.backend, pcfg.depth.params).estimate(clip.select(todo))
                for k, d in zip(todo, depth):
                    _write(folder / f"{int(clip.frames[k]):06d}.png", depth_png_bytes(d))
    print(f"wrote {', '.join(sorted(stages))} to {args.out}")
    return 0


def _write(path: Path, data: bytes) -> None:
    from egotraj_builders.work import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, data)
