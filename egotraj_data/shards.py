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
                check_member_name(m.name, shard)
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


def scan_member_names(path: str | os.PathLike) -> int:
    """Check every member name of a shard without reading payloads; return the member count."""
    shard = os.fspath(path)
    n = 0
    try:
        with tarfile.open(shard, "r:*") as tar:
            for m in tar:
                check_member_name(m.name, shard)
                n += 1
    except (tarfile.TarError, EOFError, OSError) as e:
        raise ShardError(f"{shard}: corrupt or unreadable shard ({type(e).__name__}: {e})") from None
    return n


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


MANIFEST = "manifest.json"


def write_manifest(root: str | os.PathLike) -> dict:
    """Write ``root/manifest.json``: the sha256 and size of every ``data/*.tar`` (atomically); return it."""
    import json
    from pathlib import Path

    root = Path(root)
    files = {p.relative_to(root).as_posix(): {"sha256": sha256_file(p), "bytes": p.stat().st_size}
             for p in sorted((root / "data").glob("*.tar"))}
    man = {"format": "egotraj-manifest", "version": 1, "files": files}
    tmp = root / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(man, indent=1, sort_keys=True))
    os.replace(tmp, root / MANIFEST)
    return man
