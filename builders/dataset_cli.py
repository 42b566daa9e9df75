"""``egotraj build | stats | viz | publish``: building, inspecting and publishing the dataset."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def args_build(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", choices=("egoexo4d", "hot3d", "all"), help="which raw dataset (all = both)")
    p.add_argument("--root", type=Path, help="raw dataset root (egoexo4d / hot3d)")
    p.add_argument("--egoexo4d", type=Path, help="Ego-Exo4D root (with 'all')")
    p.add_argument("--hot3d", type=Path, help="HOT3D-Clips root (with 'all')")
    p.add_argument("--out", type=Path, required=True, help="dataset directory to write (resumable)")
    p.add_argument("--workers", type=int, default=1, help="parallel clip workers (default 1)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--backends", default="auto",
                   help="'auto' (oracles for the synthetic sidecar), a preset (egotraj|paper|release) or a YAML file")
    p.add_argument("--shard-size", type=int, default=1000, help="samples per shard (default 1000)")


def run_build(args: argparse.Namespace) -> int:
    from egotraj_builders.build import BuildConfig, build

    if args.source == "all":
        roots = {"egoexo4d": args.egoexo4d, "hot3d": args.hot3d}
        if not roots["egoexo4d"] or not roots["hot3d"]:
            raise ValueError("egotraj build all needs --egoexo4d RAW_E and --hot3d RAW_H")
    else:
        if not args.root:
            raise ValueError(f"egotraj build {args.source} needs --root RAW")
        roots = {args.source: args.root}
    from egotraj_builders.config import read_overrides

    preset, overrides = "egotraj", None
    if args.backends in ("paper", "release", "egotraj"):
        preset = args.backends
    elif args.backends != "auto":
        overrides = read_overrides(args.backends)
    cfg = BuildConfig(preset=preset, overrides=overrides, shard_maxcount=args.shard_size)
    summary = build(args.out, cfg=cfg, workers=args.workers, executor=args.executor, **roots)
    for split, s in summary["splits"].items():
        print(f"{split}: {s['num_examples']} samples, {s['num_bytes'] / 1e6:.1f} MB")
    print(f"dropped clips: {summary['failures']} (see {args.out / 'failures.jsonl'})")
    return 0


def args_stats(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", type=Path)
    p.add_argument("--plots", type=Path, default=None, help="folder for the PNG plots (default DATASET/plots)")
    p.add_argument("--json", action="store_true", help="print the tables as JSON")


def run_stats(args: argparse.Namespace) -> int:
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
    return 0


def args_viz(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", type=Path)
    p.add_argument("--key", required=True)
    p.add_argument("--out", type=Path, required=True)


def run_viz(args: argparse.Namespace) -> int:
    from egotraj_builders.viz import draw

    from egotraj_data.records import from_sample
    from egotraj_data.shards import iter_samples

    for shard in sorted((args.dataset / "data").glob("*.tar")):
        for s in iter_samples(shard):
            if s["__key__"] == args.key:
                print(f"wrote {draw(from_sample(s), args.out)}")
                return 0
    raise KeyError(f"{args.dataset}: no sample with key {args.key!r}")


def args_publish(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", type=Path)
    p.add_argument("--repo", required=True, help="Hub dataset repo id, e.g. org/egotraj")
    p.add_argument("--private", action="store_true")
    p.add_argument("--endpoint", default=None, help="Hub endpoint (default HF_ENDPOINT or huggingface.co)")


def run_publish(args: argparse.Namespace) -> int:
    from egotraj_builders.publish import publish

    print(f"published {args.dataset} to {publish(args.dataset, args.repo, private=args.private, endpoint=args.endpoint)}")
    return 0
