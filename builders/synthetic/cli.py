"""``egotraj synth``: write synthetic raw datasets in the real layouts, or one plain clip directory."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_args(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj synth``."""
    from egotraj_builders.synthetic.io import VIDEO_CODECS

    sub = p.add_subparsers(dest="layout", metavar="LAYOUT", required=True)
    for name, count, help_ in (("egoexo4d", "--takes", "takes in the Ego-Exo4D layout"),
                               ("hot3d", "--clips", "clips in the HOT3D-Clips layout"),
                               ("clip", None, "one clip in the clip-directory contract of `egotraj extract`")):
        q = sub.add_parser(name, help=help_, description=help_)
        q.add_argument("--out", required=True, type=Path, help="output directory")
        if count:
            q.add_argument(count, dest="count", type=int, default=4, help="how many (default 4)")
        q.add_argument("--seed", type=int, default=0, help="random seed (outputs are byte-identical per seed)")
        q.add_argument("--size", type=int, default=448, help="square image size in pixels (default 448)")
        q.add_argument("--supersample", type=int, default=2,
                       help="colour samples per pixel: 1, 2 (diagonal pair, default) or a square (4 = 2x2 grid)")
        q.add_argument("--head-motion", type=float, default=1.0,
                       help="scale of the head motion (1 = ~2 deg / 1.5 cm; 0 = still camera)")
        q.add_argument("--threads", type=int, default=1, help="ray-casting threads (default 1)")
        q.add_argument("--directed", action="store_true",
                       help="grounded descriptions: 'to the left', 'clockwise', 'towards himself' decide the motion")
        if name == "egoexo4d":
            q.add_argument("--actions", type=int, default=2, help="described actions per take (default 2)")
            q.add_argument("--video-codec", choices=tuple(VIDEO_CODECS), default="mp4v",
                           help="the MP4's codec: mp4v (lossy, default) or ffv1 (lossless: what the codec costs)")
        if name == "clip":
            q.add_argument("--fps", type=float, default=20.0)
            q.add_argument("--depth-noise", type=float, default=0.0,
                           help="monocular-like depth error level (0.02 = 2 %%); 0 = exact depth")
            q.add_argument("--no-depth", action="store_true", help="omit depth/ (the depth backend estimates it)")
        q.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Write a synthetic raw set in the chosen layout."""
    from egotraj_builders.synthetic.world import TakeConfig

    if args.size < 16 or args.size > 1408:
        raise ValueError(f"--size must be in [16, 1408], got {args.size}")
    cfg = TakeConfig(width=args.size, height=args.size, supersample=args.supersample, threads=args.threads,
                     head_rot_deg=2.0 * args.head_motion, head_trans_cm=1.5 * args.head_motion,
                     directed=args.directed)
    if args.layout == "egoexo4d":
        from dataclasses import replace

        from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d

        cfg = replace(cfg, actions=args.actions, video_codec=args.video_codec)
        summary = write_egoexo4d(args.out, args.count, args.seed, cfg, progress=not args.quiet)
        print(f"wrote {len(summary['takes'])} takes to {args.out}")
    elif args.layout == "hot3d":
        from egotraj_builders.synthetic.hot3d_layout import write_hot3d

        summary = write_hot3d(args.out, args.count, args.seed, cfg, progress=not args.quiet)
        print(f"wrote {len(summary['clips'])} clips to {args.out}")
    else:
        from egotraj_builders.synthetic.clip_layout import write_clip

        rec = write_clip(args.out, args.seed, cfg, fps=args.fps, depth=not args.no_depth,
                         noise_level=args.depth_noise, progress=not args.quiet)
        print(f"wrote {len(rec['frames'])} frames ({rec['text']!r}) to {args.out}")
    return 0
