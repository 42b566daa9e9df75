"""The dataset directory's layout, and the card metadata ``datasets.load_dataset`` reads from it.

::

    DATASET/
      README.md              the card: YAML (configs, dataset_info: features and splits) + prose
      data/<split>-%05d.tar  WebDataset shards (the ``default`` config), split in train / validation / test
      manifest.json          sha256 and size of every shard
      stats.json             per-dimension statistics (the tokenizer's bounds)
      failures.jsonl         every dropped clip with its stage and reason (builds only)

Builders write it, :mod:`egotraj_data.loading` reads it; both take the names from here.
"""

from __future__ import annotations

from egotraj_data.schema import SPLITS, card_features_yaml

DATA_DIR = "data"
SHARD_PATTERN = "{split}-%05d.tar"


def shard_glob(split: str) -> str:
    """The glob of a split's shards, relative to the dataset directory (``data/train-*.tar``)."""
    return f"{DATA_DIR}/{split}-*.tar"


def card_metadata(splits: dict[str, dict]) -> dict:
    """The card's ``configs`` and ``dataset_info`` for ``splits`` (name -> ``num_examples``, ``num_bytes``).

    ``datasets`` needs every split's ``num_bytes`` and ``num_examples``, else it ignores the whole block.
    """
    names = [s for s in SPLITS if s in splits]
    return {
        "configs": [{"config_name": "default", "default": True,
                     "data_files": [{"split": s, "path": shard_glob(s)} for s in names]}],
        "dataset_info": {"features": card_features_yaml(),
                         "splits": [{"name": s, "num_bytes": int(splits[s]["num_bytes"]),
                                     "num_examples": int(splits[s]["num_examples"])} for s in names]},
    }
