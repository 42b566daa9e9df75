"""``egotraj build | stats | viz | publish``: building, inspecting and publishing the dataset."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

STAGE_FLAGS = ("describe", "rigidity", "localize", "segment", "depth")


def add_source_args(p: argparse.ArgumentParser) -> None:
    """Which raw data and which backends: shared by ``egotraj build``, ``clips`` and ``precompute``."""
    p.add_argument("source", choices=("egoexo4d", "hot3d", "all"), help="which raw dataset (all = both)")
    p.add_argument("--root", type=Path, help="raw dataset root (egoexo4d / hot3d)")
    p.add_argument("--egoexo4d", type=Path, help="Ego-Exo4D root (with 'all')")
    p.add_argument("--hot3d", type=Path, help="HOT3D-Clips root (with 'all')")
    p.add_argument("--backends", default="auto",
                   help="'auto' (the sources' backends; oracles for a synthetic sidecar), a preset "
                        "(egotraj|paper|release) or a YAML file of stage overrides")
    for stage in STAGE_FLAGS:
        p.add_argument(f"--{stage}", default=None, metavar="BACKEND",
                       help=f"{stage} backend for every source (e.g. offline: --localize window --rigidity lexicon)")
    p.add_argument("--precomputed", type=Path, default=None,
                   help="directory written by `egotraj precompute`: its depth / masks / spans replace those stages")
    p.add_argument("--pinhole-focal", type=float, default=None,
                   help="focal length (pixels at 1408²) of the undistorted frames (default: the release's 605.343)")
    p.add_argument("--min-displacement", type=float, default=None,
                   help="HOT3D: least displacement (m) of a window's object to keep it (default: the paper's 0.10)")


def source_roots(args: argparse.Namespace) -> dict[str, Path]:
    """``{source: root}`` from the arguments; ``ValueError`` naming the missing flag."""
    if args.source == "all":
        if not args.egoexo4d or not args.hot3d:
            raise ValueError(f"egotraj {args.command} all needs --egoexo4d RAW_E and --hot3d RAW_H")
        return {"egoexo4d": args.egoexo4d, "hot3d": args.hot3d}
    if not args.root:
        raise ValueError(f"egotraj {args.command} {args.source} needs --root RAW")
    return {args.source: args.root}


def build_config(args: argparse.Namespace, **kw):
    """The :class:`BuildConfig` the arguments ask for (checked when the build starts)."""
    from egotraj_builders.build import BuildConfig
    from egotraj_builders.config import read_overrides

    preset, overrides = "egotraj", {}
    if args.backends in ("paper", "release", "egotraj"):
        preset = args.backends
    elif args.backends != "auto":
        overrides = read_overrides(args.backends)
    if args.precomputed:
        from egotraj_builders.stages.precomputed import overrides_for

        overrides.update(overrides_for(args.precomputed))
    overrides.update({s: getattr(args, s) for s in STAGE_FLAGS if getattr(args, s)})
    readers: dict = {"egoexo4d": {}, "hot3d": {}}
    if args.pinhole_focal is not None:
        for r in readers.values():
            r["pinhole_focal"] = args.pinhole_focal
    if args.min_displacement is not None:
        readers["hot3d"]["min_displacement_m"] = args.min_displacement
    return BuildConfig(preset=preset, overrides=overrides or None, readers={k: v for k, v in readers.items() if v},
                       **kw)


def args_build(p: argparse.ArgumentParser) -> None:
    """The subcommand's arguments."""
    add_source_args(p)
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write (resumable)")
    p.add_argument("--workers", type=int, default=1, help="parallel clip workers (default 1)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--shard-size", type=int, default=1000, help="samples per shard (default 1000)")
    p.add_argument("--overwrite", action="store_true", help="replace another dataset found in --out")


def run_build(args: argparse.Namespace) -> int:
    """Build; print the splits and where the dropped clips are listed."""
    from egotraj_builders.build import build

    roots = source_roots(args)
    summary = build(args.out, cfg=build_config(args, shard_maxcount=args.shard_size), workers=args.workers,
                    executor=args.executor, overwrite=args.overwrite, **roots)
    for split, s in summary["splits"].items():
        print(f"{split}: {s['num_examples']} samples, {s['num_bytes'] / 1e6:.1f} MB")
    for source in roots:
        skipped = ", ".join(f"{v} {k}" for k, v in summary[source].get("skipped", {}).items())
        if skipped:
            print(f"{source}: skipped {skipped}")
    print(f"dropped clips: {summary['failures']} (see {args.out / 'failures.jsonl'})")
    if not summary["splits"]:
        print(f"egotraj build: no sample was kept; every clip is in {args.out / 'failures.jsonl'}", file=sys.stderr)
        return 5
    return 0


def args_stats(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj stats``."""
    p.add_argument("dataset", type=Path)
    p.add_argument("--plots", type=Path, default=None, help="folder for the PNG plots (default DATASET/plots)")
    p.add_argument("--json", action="store_true", help="print the tables as JSON")


def run_stats(args: argparse.Namespace) -> int:
    """Print the paper's Tab. 1 and Tab. 6 of a built dataset and write its plots."""
    from egotraj_builders.stats import format_tables, plot, read_trajectories, table1, table6

    records = read_trajectories(args.dataset)
    if not records:
        raise ValueError(f"{args.dataset}: no samples in data/*.tar")
    if args.json:
        print(json.dumps({"table1": {s: table1([r for r in records if r["split"] == s])
                                     for s in sorted({r["split"] for r in records})},
                          "table6": table6(records)}, indent=1))
    else:
        print(format_tables(records))
    for p in plot(records, args.plots or args.dataset / "plots"):
        print(f"wrote {p}")
    print(f"wrote {gallery_of(args.dataset, args.plots or args.dataset / 'plots')}")
    return 0


def gallery_of(dataset: Path, out_dir: Path, per_verb: int = 3) -> Path:
    """``out_dir/gallery_verbs.png``: a few samples of every frequent verb (images decoded for those only)."""
    from collections import Counter

    from egotraj_builders.stats import read_records
    from egotraj_builders.viz import gallery

    taken: Counter = Counter()

    def want(key, meta) -> bool:
        taken[meta["verb"]] += 1
        return taken[meta["verb"]] <= per_verb

    return gallery(read_records(dataset, want=want), out_dir / "gallery_verbs.png", per_verb=per_verb)


def args_viz(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj viz``."""
    p.add_argument("dataset", type=Path)
    p.add_argument("--key", required=True)
    p.add_argument("--out", type=Path, default=None, help="PNG figure (default DATASET/plots/viz_<key>.png)")
    p.add_argument("--video", type=Path, default=None, help="also an .mp4 or .gif of the box over every step")
    p.add_argument("--frames", type=Path, default=None,
                   help="a folder of the clip's frames, one image per step in name order (e.g. a clip directory's "
                        "frames/): the video draws each step over its frame instead of the first")


def run_viz(args: argparse.Namespace) -> int:
    """Draw one sample's trajectory figure (and video)."""
    import cv2
    from egotraj_builders.clip_dir import read_image
    from egotraj_builders.stats import read_records
    from egotraj_builders.viz import figure, video

    recs = read_records(args.dataset, want=lambda key, meta: key == args.key)
    if not recs:
        raise KeyError(f"{args.dataset}: no sample with key {args.key!r}")
    print(f"wrote {figure(recs[0], args.out or args.dataset / 'plots' / f'viz_{args.key}.png')}")
    if args.video:
        frames = None
        if args.frames:
            paths = sorted(p for p in args.frames.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
            frames = [read_image(p, cv2.IMREAD_COLOR)[..., ::-1] for p in paths]
        print(f"wrote {video(recs[0], args.video, frames=frames)}")
    return 0


def args_publish(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj publish``."""
    p.add_argument("dataset", type=Path)
    p.add_argument("--repo", required=True, help="Hub dataset repo id, e.g. org/egotraj")
    p.add_argument("--private", action="store_true")
    p.add_argument("--endpoint", default=None, help="Hub endpoint (default HF_ENDPOINT or huggingface.co)")


def run_publish(args: argparse.Namespace) -> int:
    """Upload a verified dataset to the Hub."""
    from egotraj_builders.publish import publish

    print(f"published {args.dataset} to {publish(args.dataset, args.repo, private=args.private, endpoint=args.endpoint)}")
    return 0
