"""The dataset directory's layout, and the card metadata ``datasets.load_dataset`` reads from it.

::

    DATASET/
      README.md              the card: YAML (configs, dataset_info: features and splits) + prose
      data/<split>-%05d.tar  WebDataset shards (the ``default`` config), split in train / validation / test
      trajectories/<split>-%05d.parquet
                             the ``trajectories`` config: a file per shard, flat typed columns, no images
      manifest.json          sha256 and size of every shard and Parquet file
      plots/                 example pictures per split (shown by the card), the stats' plots
      stats.json             per-dimension statistics (the tokenizer's bounds)
      failures.jsonl         every dropped clip with its stage and reason (builds only)

Builders write it, :mod:`egotraj_data.loading` reads it; both take the names from here.
"""

from __future__ import annotations

from egotraj_data.schema import SPLITS, TRAJECTORY_CONFIG, card_features_yaml

DATA_DIR = "data"
SHARD_PATTERN = "{split}-%05d.tar"
PARQUET_DIR = "trajectories"
PLOTS_DIR = "plots"


def shard_glob(split: str) -> str:
    """The glob of a split's shards, relative to the dataset directory (``data/train-*.tar``)."""
    return f"{DATA_DIR}/{split}-*.tar"


def parquet_glob(split: str) -> str:
    """The glob of a split's Parquet files, relative to the dataset directory."""
    return f"{PARQUET_DIR}/{split}-*.parquet"


def example_plot(split: str) -> str:
    """The card's example picture of a split, relative to the dataset directory."""
    return f"{PLOTS_DIR}/example_{split}.png"


def load_dataset_kwargs(config: str) -> dict:
    """What ``datasets.load_dataset(DATASET, config, **kwargs)`` needs besides the config name.

    ``datasets`` (5.2) picks one builder for a whole repository, from its first config's files
    (huggingface/datasets#7101), so the Parquet config is loaded with ``data_dir="trajectories"``, which
    makes it infer the Parquet builder from that folder; the features come from the files' own metadata.
    """
    return {"data_dir": PARQUET_DIR} if config == TRAJECTORY_CONFIG else {}


def card_metadata(splits: dict[str, dict], trajectories: dict[str, dict] | None = None) -> dict:
    """The card's ``configs`` and ``dataset_info`` (name -> ``num_examples``, ``num_bytes`` per split).

    ``splits`` sizes the ``default`` config's shards, ``trajectories`` the Parquet files of the config of that
    name (left out when None). ``datasets`` needs every split's ``num_bytes`` and ``num_examples``, else it
    ignores the whole block.
    """
    configs = [("default", splits, shard_glob)]
    if trajectories is not None:
        configs.append((TRAJECTORY_CONFIG, trajectories, parquet_glob))
    out: dict = {"configs": [], "dataset_info": []}
    for name, sizes, glob in configs:
        names = [s for s in SPLITS if s in sizes]
        out["configs"].append({"config_name": name, **({"default": True} if name == "default" else {}),
                               "data_files": [{"split": s, "path": glob(s)} for s in names]})
        out["dataset_info"].append({
            "config_name": name, "features": card_features_yaml(name),
            "splits": [{"name": s, "num_bytes": int(sizes[s]["num_bytes"]),
                        "num_examples": int(sizes[s]["num_examples"])} for s in names]})
    return out
