"""Per-clip results of a build: committed atomically, keyed by what produced them, run in parallel.

Each clip task's result lives in ``DATASET/.work/clips/<split>/``: ``<key>.tar`` (the sample, when kept) and
``<key>.json`` (its fingerprint and status, written last). A result is reused only when its fingerprint
matches: the task (text, times, paths), the raw files it reads (size and modification time), the pipeline
config's hash and the package version; anything else is recomputed. A killed build leaves whole results or
none, so a resume gives byte-identical shards.

Workers of the process pool exit when the build process dies (parent-death signal on Linux, and a watchdog
thread everywhere), so a ``kill -9`` leaves no orphan committing clips.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from contextlib import contextmanager
from pathlib import Path

from egotraj_builders.readers.common import ClipTask

from egotraj_data import __version__
from egotraj_data.records import encode_member, to_sample


def _file_stamp(path: str | None) -> list | None:
    if not path:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return [str(path), None]
    return [str(path), st.st_size, st.st_mtime_ns]


def fingerprint(task: ClipTask, params_hash: str) -> str:
    """sha256 of everything a clip's result depends on (see the module docstring)."""
    files = [task.media, task.calibration, task.meta.get("trajectory"), task.meta.get("timesync"),
             None if not task.sidecar else str(Path(task.sidecar) / "gt.json")]
    doc = {"task": {k: getattr(task, k) for k in ("source", "split", "key", "take_uid", "text", "timestamp",
                                                   "start_s", "end_s", "object_name")},
           "meta": {k: v for k, v in sorted(task.meta.items()) if isinstance(v, (str, int, float, bool, type(None)))},
           "files": [_file_stamp(f) for f in files], "params": params_hash, "version": __version__}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


@contextmanager
def replacing(path: Path):
    """A temporary sibling of ``path`` to write, so that ``path`` is never half-written.

    It is renamed onto ``path`` when the block ends without an error, and removed when the block raises.
    """
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary sibling and a rename (never half-written)."""
    with replacing(path) as tmp:
        tmp.write_bytes(data)


def write_sample_tar(path: Path, record: dict) -> None:
    """One sample as a tar with fixed metadata (mtime 0, no owner), atomically."""
    import webdataset as wds

    sample = to_sample(record)
    with replacing(path) as tmp, open(tmp, "wb") as f, wds.TarWriter(f, mtime=0, user="", group="", mode=0o644) as w:
        w.write({k: (v if k == "__key__" else encode_member(k, v)) for k, v in sample.items()})


class WorkDir:
    """The committed per-clip results under ``root`` (``.work/clips``)."""

    def __init__(self, root: Path):
        """Use (and create) ``root``."""
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def paths(self, task: ClipTask) -> tuple[Path, Path]:
        """``(<key>.tar, <key>.json)`` of a task."""
        d = self.root / task.split
        return d / f"{task.key}.tar", d / f"{task.key}.json"

    def status(self, task: ClipTask, fp: str) -> str | None:
        """``"ok"`` / ``"failed"`` if a result with fingerprint ``fp`` is committed, else None (stale or absent)."""
        tar, meta = self.paths(task)
        try:
            doc = json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        if doc.get("fingerprint") != fp or (doc.get("status") == "ok" and not tar.exists()):
            return None
        return doc.get("status")

    def commit(self, task: ClipTask, fp: str, result: dict) -> str:
        """Commit ``{"record": ...}`` or ``{"failed": {...}}``: the sample first, the marker last."""
        tar, meta = self.paths(task)
        tar.parent.mkdir(parents=True, exist_ok=True)
        meta.unlink(missing_ok=True)
        if "failed" in result:
            tar.unlink(missing_ok=True)
            doc = {"fingerprint": fp, "status": "failed", "key": task.key, "split": task.split,
                   "source": task.source, **result["failed"]}
        else:
            write_sample_tar(tar, result["record"])
            doc = {"fingerprint": fp, "status": "ok", "key": task.key, "split": task.split, "source": task.source}
        atomic_write(meta, json.dumps(doc, sort_keys=True).encode())
        return doc["status"]

    def prune(self, tasks: list[ClipTask]) -> int:
        """Delete results of tasks that no longer exist (another raw root, an edited annotation); count them."""
        live = {(t.split, t.key) for t in tasks}
        n = 0
        for p in sorted(self.root.glob("*/*")):
            key = p.name.split(".")[0]
            if ".tmp" in p.name:  # the half-written file of a killed worker
                p.unlink()
            elif (p.parent.name, key) not in live:
                p.unlink()
                n += p.suffix == ".json"
        return n

    def failures(self, tasks: list[ClipTask]) -> list[dict]:
        """The failure rows of ``tasks``, in task order."""
        rows = []
        for t in tasks:
            doc = json.loads(self.paths(t)[1].read_text())
            if doc.get("status") == "failed":
                rows.append({k: v for k, v in doc.items() if k not in ("fingerprint", "status")})
        return rows


def die_with_parent(build_pid: int | None = None) -> None:
    """Make this worker process exit when the build dies.

    Make this (worker) process exit when the build dies: PR_SET_PDEATHSIG on Linux, and a watchdog thread
    that checks every 0.5 s that the build process (``build_pid``, else the parent) is still there.
    """
    import signal
    import sys

    parent = os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def gone() -> bool:
        if os.getppid() != parent:
            return True
        if build_pid is None:
            return False
        try:
            os.kill(build_pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False

    def watch():
        import time

        while True:
            if gone():
                os._exit(3)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True, name="egotraj-parent-watchdog").start()
