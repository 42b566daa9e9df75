"""Loading the EgoTraj dataset: ``load`` (Hugging Face ``datasets``) and ``webdataset_pipeline`` (plain
WebDataset for PyTorch). Both verify the manifest's checksums and member names first, and return
records in the schema's types (arrays as numpy, images decoded, scalars flattened from ``meta.json``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from egotraj_data.records import from_sample
from egotraj_data.shards import ShardError, iter_samples, scan_member_names, sha256_file

SPLIT_ALIASES = {"val": "validation", "valid": "validation"}


def resolve(name_or_path: str | os.PathLike, *, revision: str | None = None) -> Path:
    """A local dataset directory, or a Hub dataset repo id fetched with ``snapshot_download``."""
    p = Path(name_or_path)
    if p.is_dir():
        return p
    from huggingface_hub import snapshot_download

    return Path(snapshot_download(str(name_or_path), repo_type="dataset", revision=revision))


def shard_paths(root: Path, split: str) -> list[Path]:
    split = SPLIT_ALIASES.get(split, split)
    paths = sorted((root / "data").glob(f"{split}-*.tar"))
    if not paths:
        raise FileNotFoundError(f"{root / 'data'}: no shards for split '{split}' ({split}-*.tar)")
    return paths


def verify(root: Path, split: str | None = None) -> None:
    """Check shard checksums against ``manifest.json`` and every member name; raise ShardError naming the shard."""
    man_path = root / "manifest.json"
    manifest = json.loads(man_path.read_text()) if man_path.exists() else None
    shards: list[Path] = []
    for s in [split] if split else ["train", "validation", "test"]:
        shards += sorted((root / "data").glob(f"{SPLIT_ALIASES.get(s, s)}-*.tar"))
    for p in shards:
        rel = p.relative_to(root).as_posix()
        if manifest is not None:
            want = manifest.get("files", {}).get(rel, {}).get("sha256")
            if want is None:
                raise ShardError(f"{p}: not listed in {man_path}")
            if sha256_file(p) != want:
                raise ShardError(f"{p}: sha256 does not match {man_path} (corrupt or modified shard)")
        scan_member_names(p)


class EgoTrajDataset:
    """Map-style view over a ``datasets`` split that returns schema records (numpy arrays, decoded images).

    ``columns`` limits what is read (e.g. ``["positions", "rotvecs", "quaternions"]`` for trajectory-only
    work); :meth:`batch` reads many rows at once, which is much faster for small fields.
    """

    def __init__(self, hf_dataset, *, decode_images: bool = True):
        self.hf = hf_dataset
        self.decode_images = decode_images

    def __len__(self) -> int:
        return len(self.hf)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return from_sample(self._row(int(i)), decode_images=self.decode_images)

    def _row(self, i: int) -> dict[str, Any]:
        """One row straight from the Arrow table (3x cheaper than ``datasets``' numpy formatter)."""
        import pyarrow as pa

        table = getattr(self.hf.data, "table", None)
        if table is None or self.hf._indices is not None:  # a shuffled / selected view: the general path
            return self.hf[i]
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} rows")
        r = table.slice(i % len(self), 1)
        out: dict[str, Any] = {}
        for name in r.column_names:
            c = r.column(name)
            c = c.chunk(0) if c.num_chunks == 1 else c.combine_chunks()
            if c.null_count:
                out[name] = None
            elif isinstance(c.type, pa.ExtensionType):  # Array2D / Array3D
                out[name] = c.to_numpy()[0]
            elif pa.types.is_list(c.type) or pa.types.is_large_list(c.type):
                out[name] = c.flatten().to_numpy(zero_copy_only=False)
            else:
                out[name] = c[0].as_py()
        return out

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def batch(self, start: int, stop: int) -> list[dict[str, Any]]:
        rows = self.hf[start:stop]
        n = len(next(iter(rows.values())))
        return [from_sample({k: v[j] for k, v in rows.items()}, decode_images=self.decode_images) for j in range(n)]

    def select_columns(self, fields: list[str]) -> EgoTrajDataset:
        from egotraj_data.schema import FIELDS_BY_NAME, META_MEMBER, member_name

        cols = {"__key__"} | {member_name(FIELDS_BY_NAME[f]) for f in fields}
        keep = [c for c in self.hf.column_names if c in cols or (c == META_MEMBER and META_MEMBER in cols)]
        return EgoTrajDataset(self.hf.select_columns(keep), decode_images=self.decode_images)


def _cache_dir(root: Path) -> str | None:
    """A content-addressed Arrow cache per build (keyed by the manifest's hash).

    ``datasets`` keys the cache of a local folder by its name and file list, not by content, so a
    dataset rebuilt in place would otherwise be served stale from the cache.
    """
    import hashlib

    man = root / "manifest.json"
    if not man.exists():
        return None
    from datasets import config

    digest = hashlib.sha256(man.read_bytes()).hexdigest()[:16]
    return str(Path(config.HF_DATASETS_CACHE) / "egotraj" / digest)


def _hf_image_bytes(ds):
    """Keep image columns as raw bytes: we decode them ourselves (OpenCV when present)."""
    import datasets

    for col, feat in ds.features.items():
        if isinstance(feat, datasets.Image):
            ds = ds.cast_column(col, datasets.Image(decode=False))
    return ds


def load(name_or_path: str | os.PathLike, split: str | None = None, *, streaming: bool = False,
         verify_checksums: bool = True, decode_images: bool = True, revision: str | None = None,
         fields: list[str] | None = None):
    """Load EgoTraj (a local directory or a Hub repo id) with ``datasets``; records in schema types.

    Returns an :class:`EgoTrajDataset` (map-style) or, with ``streaming=True``, an iterable of
    records. ``split=None`` returns a dict of splits. ``fields`` restricts the columns read (and
    decoded), e.g. ``["positions", "rotvecs", "quaternions"]`` for trajectory-only work.
    """
    import datasets

    root = resolve(name_or_path, revision=revision)
    if verify_checksums:
        verify(root, SPLIT_ALIASES.get(split, split) if split else None)
    split = SPLIT_ALIASES.get(split, split) if split else None
    ds = datasets.load_dataset(str(root), split=split, streaming=streaming, cache_dir=_cache_dir(root))
    keep = _members_for(fields)
    if split is None:
        return {k: _wrap(v, streaming, decode_images, keep) for k, v in ds.items()}
    return _wrap(ds, streaming, decode_images, keep)


def _wrap(ds, streaming: bool, decode_images: bool, keep: set[str] | None = None):
    if keep is not None:
        ds = ds.select_columns([c for c in ds.column_names if c in keep or c == "meta.json"])
    ds = _hf_image_bytes(ds)
    if streaming:
        return EgoTrajStream(ds, decode_images=decode_images)
    return EgoTrajDataset(ds.with_format("numpy"), decode_images=decode_images)


class EgoTrajStream:
    """Iterable view over a streaming ``datasets`` split that yields schema records.

    ``.hf`` is the underlying ``IterableDataset`` (for ``shuffle``, ``shard`` and friends).
    """

    def __init__(self, hf_iterable, *, decode_images: bool = True):
        self.hf = hf_iterable
        self.decode_images = decode_images

    def __iter__(self):
        for row in self.hf:
            yield from_sample(row, decode_images=self.decode_images)

    def shuffle(self, seed: int = 0, buffer_size: int = 1000) -> EgoTrajStream:
        return EgoTrajStream(self.hf.shuffle(seed=seed, buffer_size=buffer_size), decode_images=self.decode_images)


def _members_for(fields: list[str] | None) -> set[str] | None:
    if fields is None:
        return None
    from egotraj_data.schema import FIELDS_BY_NAME, member_name

    unknown = [f for f in fields if f not in FIELDS_BY_NAME]
    if unknown:
        raise KeyError(f"unknown field(s) {unknown}; see `egotraj schema`")
    return {"__key__", "meta.json"} | {member_name(FIELDS_BY_NAME[f]) for f in fields}  # scalars are cheap


def webdataset_pipeline(name_or_path: str | os.PathLike, split: str = "train", *, shuffle: int | bool = False,
                        seed: int = 0, decode_images: bool = True, verify_checksums: bool = True,
                        resampled: bool = False, fields: list[str] | None = None):
    """A plain ``webdataset`` pipeline of records: shard shuffling, node and worker splitting, no pickles.

    ``fields`` (schema names, e.g. ``["positions", "rotvecs"]``) decodes only those members, which is
    what trajectory-only training wants: images are then never decoded.

    Use with ``torch.utils.data.DataLoader(pipeline, batch_size=None, num_workers=N)`` or batch inside
    with ``.batched(n)``.
    """
    import webdataset as wds

    root = resolve(name_or_path)
    if verify_checksums:
        verify(root, SPLIT_ALIASES.get(split, split))
    urls = [str(p) for p in shard_paths(root, split)]

    def expand(src):
        for item in src:
            yield from iter_samples(item["url"])

    stages = [wds.ResampledShards(urls, seed=seed) if resampled else wds.SimpleShardList(urls, seed=seed)]
    if shuffle and not resampled:
        stages.append(wds.shuffle(len(urls), seed=seed))
    stages += [wds.split_by_node, wds.split_by_worker, expand]
    if shuffle:
        stages.append(wds.shuffle(int(shuffle) if shuffle is not True else 1000, seed=seed))
    keep = _members_for(fields)

    def decode(src):  # a plain generator: wds.map would copy __key__ back into the record
        for s in src:
            if keep is not None:
                s = {k: v for k, v in s.items() if k in keep}
            yield from_sample(s, decode_images=decode_images)

    stages.append(decode)
    return wds.DataPipeline(*stages)
