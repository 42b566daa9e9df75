"""The ``egotraj`` command line: one entry point, subcommands registered in one visible table.

Each subcommand names the module that implements it (imported only when it runs) and the extra it
needs, so ``egotraj --help`` never imports torch or open3d, and a missing extra gives the exact
``pip install egotraj[...]`` to run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from dataclasses import dataclass

from egotraj_data import __version__
from egotraj_data.errors import EgoTrajError


@dataclass(frozen=True)
class Command:
    """A subcommand of ``egotraj``.

    A subcommand: ``target`` is ``"module:function"`` of a function ``(args) -> int``; ``add_args``
    is ``"module:function"`` that fills the subparser (kept light: it must not import heavy deps).
    """

    name: str
    help: str
    target: str
    add_args: str
    extra: str | None = None  # the pip extra that brings the dependencies, if any


COMMANDS: tuple[Command, ...] = (
    Command("schema", "print the sample schema's field table", "egotraj_data.cli:run_schema",
            "egotraj_data.cli:args_schema"),
    Command("synth", "write synthetic raw data in the Ego-Exo4D / HOT3D layouts, or one clip directory",
            "egotraj_builders.synthetic.cli:run", "egotraj_builders.synthetic.cli:add_args", extra="build"),
    Command("extract", "extract a 6DoF object trajectory from one clip directory",
            "egotraj_builders.extract_cli:run", "egotraj_builders.extract_cli:add_args", extra="build"),
    Command("build", "build the dataset from raw Ego-Exo4D / HOT3D (resumable, parallel)",
            "egotraj_builders.dataset_cli:run_build", "egotraj_builders.dataset_cli:args_build", extra="build"),
    Command("clips", "write every window a build would process as a clip directory (upright, poses, times)",
            "egotraj_builders.clips_cli:run", "egotraj_builders.clips_cli:add_args", extra="build"),
    Command("precompute", "run the model stages (depth, masks, spans) once and store them for later builds",
            "egotraj_builders.clips_cli:run_precompute", "egotraj_builders.clips_cli:add_precompute_args",
            extra="build"),
    Command("stats", "print the dataset's Tab. 1 / Tab. 6 statistics and write the plots",
            "egotraj_builders.dataset_cli:run_stats", "egotraj_builders.dataset_cli:args_stats", extra="build"),
    Command("viz", "draw a sample's motion (path and boxes over the first frame, 3D axes; --video mp4|gif)",
            "egotraj_builders.dataset_cli:run_viz", "egotraj_builders.dataset_cli:args_viz", extra="build"),
    Command("publish", "upload a built dataset to the Hugging Face Hub",
            "egotraj_builders.dataset_cli:run_publish", "egotraj_builders.dataset_cli:args_publish", extra="build"),
    Command("train", "fine-tune a recipe (Seq2Seq baseline, BLIP-2, LLaVA, Qwen2-VL) with trajectory tokens",
            "egotraj_models.cli:run_train", "egotraj_models.cli:args_train", extra="models"),
    Command("eval", "evaluate a trained model: Tab. 3 (ADE/FDE 3D and 2D, GD) and Tab. 5 (best-of-N)",
            "egotraj_models.cli:run_eval", "egotraj_models.cli:args_eval", extra="models"),
    Command("eval-caption", "evaluate captioners with / without trajectories: Tab. 7 (Sim_v, METEOR, BLEU-4)",
            "egotraj_models.cli:run_eval_caption", "egotraj_models.cli:args_eval_caption", extra="caption"),
    Command("setup-wordnet", "install WordNet 3.0 for the METEOR / verb metrics without nltk's downloader",
            "egotraj_models.cli:run_setup_wordnet", "egotraj_models.cli:args_setup_wordnet", extra="caption"),
)


def args_schema(p: argparse.ArgumentParser) -> None:
    """Arguments of ``egotraj schema``."""
    p.add_argument("--format", choices=("markdown", "yaml", "json"), default="markdown",
                   help="output format (default: markdown)")


def run_schema(args: argparse.Namespace) -> int:
    """Print the sample schema."""
    from egotraj_data import schema

    out = {"markdown": schema.table_markdown, "yaml": schema.table_yaml, "json": schema.table_json}[args.format]()
    print(out)
    return 0


def _resolve(spec: str) -> Callable:
    mod, _, attr = spec.partition(":")
    return getattr(importlib.import_module(mod), attr)


def build_parser() -> argparse.ArgumentParser:
    """The ``egotraj`` parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="egotraj",
        description="EgoTraj: 6DoF object manipulation trajectories from egocentric video.",
    )
    parser.add_argument("--version", action="version", version=f"egotraj {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        try:
            _resolve(cmd.add_args)(p)
        except ImportError:  # the argument module itself needs the extra: keep the command listed
            p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(_command=cmd)
    return parser


def _missing_extra(cmd: Command, err: ImportError) -> int:
    extra = f"egotraj[{cmd.extra}]" if cmd.extra else "egotraj"
    missing = getattr(err, "name", None) or str(err)
    print(f"egotraj {cmd.name}: needs '{missing}', which is not installed; run: pip install '{extra}'",
          file=sys.stderr)
    return 3


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``egotraj``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    cmd: Command | None = getattr(args, "_command", None)
    if cmd is None:
        parser.print_help()
        return 0
    try:
        fn = _resolve(cmd.target)
    except ImportError as e:
        return _missing_extra(cmd, e)
    try:
        return int(fn(args) or 0)
    except (EgoTrajError, FileNotFoundError, ValueError, KeyError, TypeError) as e:
        print(f"egotraj {cmd.name}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
