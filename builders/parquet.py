"""The ``trajectories`` config: a Parquet file per shard, flat typed columns, no images.

Written by the build from the assembled shards (so both configs hold the same samples, in the same order),
one row per sample, each column named as its schema field (:func:`egotraj_data.schema.trajectory_fields`);
arrays are nested lists (``positions`` ``list<fixed_size_list<float, 3>>``), which the Hub viewer shows and
``datasets`` reads without the WebDataset members' JSON and ``.npy`` decoding.
"""

from __future__ import annotations

from pathlib import Path

from egotraj_builders.work import replacing
from tqdm import tqdm

from egotraj_data.layout import PARQUET_DIR, shard_glob
from egotraj_data.records import from_sample, to_columns
from egotraj_data.schema import hf_trajectory_features, member_name, trajectory_fields
from egotraj_data.shards import iter_samples

ROW_GROUP = 1024


def write_trajectories(out: Path, splits: dict[str, dict]) -> dict[str, dict]:
    """Write ``out/trajectories/<shard>.parquet`` for every shard of ``splits``; returns each split's size.

    One Parquet file per shard, with the shard's samples in its order (``train-00003.tar`` ->
    ``train-00003.parquet``), so streaming readers split the config over workers as they split the shards.
    Each file is written beside its final name and renamed into place; files whose shard is gone are removed,
    so the config never lists a sample the shards do not hold.
    """
    import pyarrow.parquet as pq

    schema = hf_trajectory_features().arrow_schema
    members = {"__key__", *(member_name(f) for f in trajectory_fields())}  # decode nothing else
    folder = out / PARQUET_DIR
    folder.mkdir(parents=True, exist_ok=True)
    sizes: dict[str, dict] = {}
    written = set()
    for split in splits:
        shards = sorted(out.glob(shard_glob(split)))
        rows = 0
        for shard in tqdm(shards, desc=f"parquet {split}", unit="shard", leave=False):
            table = to_columns([from_sample({k: v for k, v in s.items() if k in members})
                                for s in iter_samples(shard)], schema)
            path = folder / f"{shard.stem}.parquet"
            with replacing(path) as tmp:
                pq.write_table(table, tmp, row_group_size=ROW_GROUP, compression="zstd")
            written.add(path.name)
            rows += table.num_rows
        sizes[split] = {"num_examples": rows,
                        "num_bytes": sum((folder / f"{p.stem}.parquet").stat().st_size for p in shards)}
    for stale in folder.glob("*.parquet"):
        if stale.name not in written:
            stale.unlink()
    return sizes
