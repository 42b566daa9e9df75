"""The dataset card: ``DATASET/README.md`` and the example pictures it shows.

YAML generated from the schema and the build, prose from the template in ``cards/``, one picture per
split in ``plots/``. Never hand-edited: ``egotraj build`` rewrites it.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml
from egotraj_builders.work import atomic_write

from egotraj_data import __version__, schema
from egotraj_data.layout import PLOTS_DIR, card_metadata, example_plot, shard_glob

SOURCES = {"train": "Ego-Exo4D", "validation": "Ego-Exo4D", "test": "HOT3D"}


def _template() -> str:
    from importlib.resources import files

    return files("egotraj_builders.cards").joinpath("egotraj.md").read_text()


def card_yaml(splits: dict[str, dict], trajectories: dict[str, dict] | None = None) -> dict:
    """The card's YAML: licence and tags, and the configs and features ``load_dataset`` reads.

    ``splits`` sizes the shards of the ``default`` config, ``trajectories`` the Parquet files of that config.
    """
    n = sum(s["num_examples"] for s in splits.values())
    size = "n<1K" if n < 1000 else "1K<n<10K" if n < 10_000 else "10K<n<100K" if n < 100_000 else "100K<n<1M"
    return {
        "license": "other", "license_name": "ego-exo4d-and-hot3d-derived",
        "license_link": "https://ego-exo4d-data.org/", "pretty_name": "EgoTraj", "language": ["en"],
        "task_categories": ["robotics"], "tags": ["webdataset", "parquet", "egocentric", "6dof", "trajectories", "egotraj"],
        "size_categories": [size], **card_metadata(splits, trajectories),
    }


def write_examples(out: Path, splits: dict[str, dict]) -> list[Path]:
    """Draw the first sample of every split into ``plots/example_<split>.png`` (the card shows them)."""
    from egotraj_builders.viz import figure

    from egotraj_data.records import from_sample
    from egotraj_data.shards import iter_samples

    paths = []
    for split in splits:
        shard = min(out.glob(shard_glob(split)))
        paths.append(figure(from_sample(next(iter(iter_samples(shard)))), out / example_plot(split)))
    for stale in (out / PLOTS_DIR).glob("example_*.png"):
        if stale not in paths:
            stale.unlink()
    return paths


def write_card(out: Path, splits: dict[str, dict], trajectories: dict[str, dict] | None = None) -> Path:
    """Write ``out/README.md`` from the template, the schema and the build's splits and stats."""
    stats = json.loads((out / "stats.json").read_text()) if (out / "stats.json").exists() else {}
    rows = "\n".join(f"| {s} | {v['num_examples']} | {SOURCES.get(s, '')} |" for s, v in splits.items())
    backends = ", ".join(sorted(stats.get("backends", []))) or "see each sample's `backends` field"
    synthetic = stats.get("sources", {}).get("synthetic_sidecar", False)
    note = ("**This build was made from the synthetic world shipped with `egotraj`** (raw data rendered in the "
            "Ego-Exo4D and HOT3D layouts with exact ground truth), not from the real datasets." if synthetic else "")
    pictures = "\n\n".join(f"![a {s} sample]({example_plot(s)})" for s in splits if (out / example_plot(s)).exists())
    text = _template().format(yaml=yaml.safe_dump(card_yaml(splits, trajectories), sort_keys=False).strip(),
                              version=__version__, split_rows=rows, schema_table=schema.table_markdown(),
                              backends=backends, synthetic_note=note,
                              examples=pictures or "(this build was made without pictures: `plots=False`)")
    path = out / "README.md"
    atomic_write(path, text.encode())
    return path
