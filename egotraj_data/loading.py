"""Loading the EgoTraj dataset.

Loading the EgoTraj dataset: ``load`` (Hugging Face ``datasets``) and ``webdataset_pipeline`` (plain
WebDataset for PyTorch). Both verify the manifest's checksums and member names first, and return
records in the schema's types (arrays as numpy, images decoded, scalars flattened from ``meta.json``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from egotraj_data.arrow_rows import arrow_rows, large_columns, plain
from egotraj_data.layout import DATA_DIR, PARQUET_DIR, load_dataset_kwargs
from egotraj_data.records import from_row, from_sample
from egotraj_data.schema import FIELDS, FIELDS_BY_NAME, META_MEMBER, TRAJECTORY_CONFIG, member_name, trajectory_fields
from egotraj_data.shards import MANIFEST, ShardError, iter_samples, scan_samples, sha256_file

#: the members every sample must have (the schema's required fields)
REQUIRED_MEMBERS = tuple(dict.fromkeys(member_name(f) for f in FIELDS if f.required and f.name != "key"))

SPLIT_ALIASES = {"val": "validation", "valid": "validation"}


def resolve(name_or_path: str | os.PathLike, *, revision: str | None = None) -> Path:
    """A local dataset directory, or a Hub dataset repo id fetched with ``snapshot_download``."""
    p = Path(name_or_path)
    if p.is_dir():
        return p
    from huggingface_hub import snapshot_download

    return Path(snapshot_download(str(name_or_path), repo_type="dataset", revision=revision))


def shard_paths(root: Path, split: str) -> list[Path]:
    """The shards of ``split`` under ``root/data``, sorted."""
    split = SPLIT_ALIASES.get(split, split)
    paths = sorted((root / "data").glob(f"{split}-*.tar"))
    if not paths:
        raise FileNotFoundError(f"{root / 'data'}: no shards for split '{split}' ({split}-*.tar)")
    return paths


def read_manifest(root: Path) -> dict:
    """``root/manifest.json`` checked: ``{"files": {relative path: {"sha256": hex, ...}}}``; ShardError naming it."""
    path = root / MANIFEST
    try:
        man = json.loads(path.read_text())
    except FileNotFoundError:
        raise ShardError(f"{path}: missing, so the shards cannot be verified; rebuild or re-download the dataset, "
                         "or load with verify_checksums=False to skip the check") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ShardError(f"{path}: not a valid manifest ({type(e).__name__}: {e})") from None
    files = man.get("files") if isinstance(man, dict) else None
    if not isinstance(files, dict) or not all(isinstance(v, dict) and isinstance(v.get("sha256"), str)
                                              for v in files.values()):
        raise ShardError(f"{path}: not a valid manifest (needs 'files': {{path: {{'sha256': ...}}}})")
    return man


def _checked_files(root: Path, manifest: dict, folder: str, splits: list[str], suffix: str) -> list[Path]:
    """A config's files of ``splits``, each listed in the manifest with a matching sha256, none missing."""
    files = [p for s in splits for p in sorted((root / folder).glob(f"{s}-*{suffix}"))]
    listed = {k for k in manifest["files"] if any(k.startswith(f"{folder}/{s}-") for s in splits)}
    missing = sorted(listed - {p.relative_to(root).as_posix() for p in files})
    if missing:
        raise ShardError(f"{root / missing[0]}: listed in {root / MANIFEST} but missing")
    for p in files:
        want = manifest["files"].get(p.relative_to(root).as_posix(), {}).get("sha256")
        if want is None:
            raise ShardError(f"{p}: not listed in {root / MANIFEST} (a stray or copied file?)")
        if sha256_file(p) != want:
            raise ShardError(f"{p}: sha256 does not match {root / MANIFEST} (corrupt or modified file)")
    return files


def verify(root: Path, split: str | None = None, config: str = "default") -> None:
    """Check a config's files against ``manifest.json`` and their contents; raise ShardError naming what is wrong.

    Every file of the split(s) must be listed with its sha256 and every listed file present; no key may
    appear twice. Shards: member names must be safe and every sample carry the schema's required members.
    Parquet files (``config="trajectories"``): the columns must be the schema's trajectory fields.
    """
    manifest = read_manifest(root)
    splits = [SPLIT_ALIASES.get(split, split)] if split else ["train", "validation", "test"]
    keys: dict[str, Path] = {}

    def unique(key: str, p: Path) -> None:
        if key in keys:
            raise ShardError(f"{p}: sample key {key!r} is also in {keys[key]}")
        keys[key] = p

    if config == TRAJECTORY_CONFIG:
        import pyarrow.parquet as pq

        want = [f.name for f in trajectory_fields()]
        for p in _checked_files(root, manifest, PARQUET_DIR, splits, ".parquet"):
            if pq.read_schema(p).names != want:
                raise ShardError(f"{p}: columns {pq.read_schema(p).names} are not the schema's {want}")
            for key in pq.read_table(p, columns=["key"]).column("key").to_pylist():
                unique(key, p)
        return
    for p in _checked_files(root, manifest, DATA_DIR, splits, ".tar"):
        for key, members in scan_samples(p).items():
            unique(key, p)
            absent = [m for m in REQUIRED_MEMBERS if m not in members]
            if absent:
                raise ShardError(f"{p}: sample {key!r} lacks member(s) {absent} (a stray member, or a damaged shard)")


def _unverified(root: Path) -> None:
    import warnings

    warnings.warn(f"{root}: loading without checking the shards against manifest.json (verify_checksums=False)",
                  stacklevel=3)


def _converted(row: dict[str, Any], convert, decode_images: bool) -> dict[str, Any]:
    """A row as a record: ``convert(row)``, or (``convert=None``, the default config) :func:`from_sample`."""
    return convert(row) if convert else from_sample(row, decode_images=decode_images)


class EgoTrajDataset:
    """Map-style view over a ``datasets`` split that returns schema records (numpy arrays, decoded images).

    ``columns`` limits what is read (e.g. ``["positions", "rotvecs", "quaternions"]`` for trajectory-only
    work); :meth:`batch` reads many rows at once, which is much faster for small fields. ``convert`` turns a
    row into a record: :func:`~egotraj_data.records.from_sample` for the WebDataset config, ``from_row``
    for the ``trajectories`` config.
    """

    def __init__(self, hf_dataset, *, decode_images: bool = True, convert=None):
        self.hf = hf_dataset
        self.decode_images = decode_images
        self.convert = convert
        self._table = None  # the Arrow table with plain list columns, made on first use
        self._large: frozenset[str] = frozenset()

    def _record(self, row: dict[str, Any]) -> dict[str, Any]:
        return _converted(row, self.convert, self.decode_images)

    def __getstate__(self) -> dict[str, Any]:  # workers rebuild the plain table from the memory-mapped one
        return {**self.__dict__, "_table": None}

    def __len__(self) -> int:
        return len(self.hf)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self._record(self._row(int(i)))

    def _row(self, i: int) -> dict[str, Any]:
        """One row straight from the Arrow table (3x cheaper than ``datasets``' numpy formatter)."""
        table = getattr(self.hf.data, "table", None)
        if table is None or self.hf._indices is not None:  # a shuffled / selected view: the general path
            return self.hf[i]
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} rows")
        if self._table is None:
            self._table = plain(table)
            self._large = large_columns(self._table)
        return arrow_rows(self._table.slice(i % len(self), 1), self._large)[0]

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def batch(self, start: int, stop: int) -> list[dict[str, Any]]:
        """Records ``start:stop`` decoded, read as one Arrow slice (no per-row formatting, dtypes kept)."""
        table = self.hf.with_format("arrow")[start:stop]
        return [self._record(row) for row in arrow_rows(table)]

    def select_columns(self, fields: list[str]) -> EgoTrajDataset:
        """The dataset with only these schema fields (and the key)."""
        keep = _columns_for(fields, self.convert is from_row)
        return EgoTrajDataset(self.hf.select_columns([c for c in self.hf.column_names if c in keep]),
                              decode_images=self.decode_images, convert=self.convert)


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


def load(name_or_path: str | os.PathLike, split: str | None = None, *, config: str = "default",
         streaming: bool = False, verify_checksums: bool = True, decode_images: bool = True,
         revision: str | None = None, fields: list[str] | None = None):
    """Load EgoTraj (a local directory or a Hub repo id) with ``datasets``; records in schema types.

    Returns an :class:`EgoTrajDataset` (map-style) or, with ``streaming=True``, an iterable of
    records. ``split=None`` returns a dict of splits. ``config``: ``"default"`` (WebDataset shards, every
    field) or ``"trajectories"`` (Parquet, every field but the images and the cloud: the fast path for
    trajectory-only work). ``fields`` restricts the columns read (and decoded), e.g.
    ``["positions", "rotvecs", "quaternions"]``.
    """
    import datasets

    if config not in ("default", TRAJECTORY_CONFIG):
        raise ValueError(f"unknown config {config!r}; EgoTraj has 'default' and '{TRAJECTORY_CONFIG}'")
    root = resolve(name_or_path, revision=revision)
    split = SPLIT_ALIASES.get(split, split) if split else None
    if verify_checksums:
        verify(root, split, config)
    else:
        _unverified(root)
    ds = datasets.load_dataset(str(root), config, split=split, streaming=streaming, cache_dir=_cache_dir(root),
                               **load_dataset_kwargs(config))
    keep = None if fields is None else _columns_for(fields, config == TRAJECTORY_CONFIG)
    convert = from_row if config == TRAJECTORY_CONFIG else None
    if split is None:
        return {k: _wrap(v, streaming, decode_images, keep, convert) for k, v in ds.items()}
    return _wrap(ds, streaming, decode_images, keep, convert)


def _wrap(ds, streaming: bool, decode_images: bool, keep: set[str] | None, convert):
    if keep is not None:
        ds = ds.select_columns([c for c in ds.column_names if c in keep])
    if convert is None:
        ds = _hf_image_bytes(ds)
    if streaming:
        return EgoTrajStream(ds, decode_images=decode_images, convert=convert)
    return EgoTrajDataset(ds.with_format("numpy"), decode_images=decode_images, convert=convert)


class EgoTrajStream:
    """Iterable view over a streaming ``datasets`` split that yields schema records.

    ``.hf`` is the underlying ``IterableDataset`` (for ``shuffle``, ``shard`` and friends).
    """

    def __init__(self, hf_iterable, *, decode_images: bool = True, convert=None):
        self.hf = hf_iterable
        self.decode_images = decode_images
        self.convert = convert

    def __iter__(self):
        for row in self.hf:
            yield _converted(row, self.convert, self.decode_images)

    def shuffle(self, seed: int = 0, buffer_size: int = 1000) -> EgoTrajStream:
        """The stream shuffled in a buffer of ``buffer_size`` samples."""
        return EgoTrajStream(self.hf.shuffle(seed=seed, buffer_size=buffer_size), decode_images=self.decode_images,
                             convert=self.convert)


def _columns_for(fields: list[str], trajectories: bool) -> set[str]:
    """The columns that hold ``fields``: field names in the ``trajectories`` config, else member names."""
    unknown = [f for f in fields if f not in FIELDS_BY_NAME]
    if unknown:
        raise KeyError(f"unknown field(s) {unknown}; see `egotraj schema`")
    if trajectories:
        names = {f.name for f in trajectory_fields()}
        absent = [f for f in fields if f not in names]
        if absent:
            raise KeyError(f"field(s) {absent} are not in the '{TRAJECTORY_CONFIG}' config (images and the "
                           "cloud are in the default config)")
        return {"key", *fields}
    return {"__key__", META_MEMBER} | {member_name(FIELDS_BY_NAME[f]) for f in fields}  # every record needs its meta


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
    else:
        _unverified(root)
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
    keep = None if fields is None else _columns_for(fields, False)

    def decode(src):  # a plain generator: wds.map would copy __key__ back into the record
        for s in src:
            if keep is not None:
                s = {k: v for k, v in s.items() if k in keep}
            yield from_sample(s, decode_images=decode_images)

    stages.append(decode)
    return wds.DataPipeline(*stages)
