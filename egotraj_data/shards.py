"""Safe reading of WebDataset shards: member-name checks, sample grouping, errors that name the shard.

Members with absolute paths or ``..`` components are rejected (they could escape an extraction
directory); nothing is ever unpickled; a truncated or corrupt tar raises :class:`ShardError` naming it.
"""

from __future__ import annotations

import hashlib
import os
import tarfile
from collections.abc import Iterator
from pathlib import PurePosixPath

from egotraj_data.errors import EgoTrajError


class ShardError(EgoTrajError, ValueError):
    """A shard is corrupt, unsafe or fails its checksum; the message names the shard."""


def check_member_name(name: str, shard: str) -> None:
    """Raise ``ShardError`` for an absolute or ``..`` member name in ``shard``."""
    p = PurePosixPath(name)
    if name.startswith(("/", "\\")) or p.is_absolute() or ".." in p.parts or (len(name) > 1 and name[1] == ":"):
        raise ShardError(f"{shard}: unsafe member name {name!r} (absolute or '..' path)")


def split_member(name: str) -> tuple[str, str]:
    """WebDataset grouping: key = path up to the first dot of the basename, rest = the field."""
    head, _, base = name.rpartition("/")
    stem, dot, ext = base.partition(".")
    key = f"{head}/{stem}" if head else stem
    return key, ext if dot else ""


def iter_samples(path: str | os.PathLike) -> Iterator[dict]:
    """Samples of one shard: ``{"__key__", "__url__", <ext>: bytes, ...}``, in tar order."""
    shard = os.fspath(path)
    current: dict | None = None
    try:
        with tarfile.open(shard, "r:*") as tar:
            for m in tar:
                check_member(m, shard)
                if not m.isfile():
                    continue
                key, ext = split_member(m.name)
                if current is not None and current["__key__"] != key:
                    yield current
                    current = None
                if current is None:
                    current = {"__key__": key, "__url__": shard}
                f = tar.extractfile(m)
                current[ext] = f.read() if f else b""
    except (tarfile.TarError, EOFError, OSError) as e:
        raise ShardError(f"{shard}: corrupt or unreadable shard ({type(e).__name__}: {e})") from None
    if current is not None:
        yield current


def check_member(m: tarfile.TarInfo, shard: str) -> None:
    """A member must have a safe name and be a regular file (links could point anywhere)."""
    check_member_name(m.name, shard)
    if m.issym() or m.islnk():
        raise ShardError(f"{shard}: member {m.name!r} is a link (to {m.linkname!r}); shards hold regular files only")


def scan_samples(path: str | os.PathLike) -> dict[str, set[str]]:
    """Key -> member names of a shard, reading names only (every member checked); ShardError naming it."""
    shard = os.fspath(path)
    out: dict[str, set[str]] = {}
    try:
        with tarfile.open(shard, "r:*") as tar:
            for m in tar:
                check_member(m, shard)
                if m.isfile():
                    key, ext = split_member(m.name)
                    out.setdefault(key, set()).add(ext)
    except (tarfile.TarError, EOFError, OSError) as e:
        raise ShardError(f"{shard}: corrupt or unreadable shard ({type(e).__name__}: {e})") from None
    return out


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


MANIFEST = "manifest.json"


def write_manifest(root: str | os.PathLike) -> dict:
    """Write ``root/manifest.json``: sha256 and size of every shard and Parquet file (atomically); return it."""
    import json
    from pathlib import Path

    from egotraj_data.layout import DATA_DIR, PARQUET_DIR

    root = Path(root)
    paths = sorted([*(root / DATA_DIR).glob("*.tar"), *(root / PARQUET_DIR).glob("*.parquet")])
    files = {p.relative_to(root).as_posix(): {"sha256": sha256_file(p), "bytes": p.stat().st_size} for p in paths}
    man = {"format": "egotraj-manifest", "version": 1, "files": files}
    tmp = root / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(man, indent=1, sort_keys=True))
    os.replace(tmp, root / MANIFEST)
    return man
