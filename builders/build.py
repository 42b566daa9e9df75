"""Building the dataset: readers -> per-clip processing (resumable, parallel) -> shards, stats, card.

Per-clip results are committed atomically to ``DATASET/.work/<split>/<key>.tar`` (or
``<key>.fail.json``); a re-run skips what is there, so a killed build resumes. Shards are then
assembled in sorted key order from those files, so an interrupted-and-resumed build and an
uninterrupted one produce byte-identical shards, with no sample lost or duplicated.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

from egotraj_builders.readers.common import ClipTask
from tqdm import tqdm

from egotraj_data.records import encode_member, to_sample
from egotraj_data.shards import iter_samples

SPLIT_ORDER = ("train", "validation", "test")


@dataclass(frozen=True)
class BuildConfig:
    """What to build with: a preset name, stage overrides as in ``--backends``, and the shard layout.

    Each source's reader names its default backends (``STAGES``), and the oracles it uses when the raw set
    carries the synthetic ground-truth sidecar (``SIDECAR_STAGES``); ``overrides`` win over both.
    """

    preset: str = "egotraj"
    overrides: dict | None = None
    shard_maxcount: int = 1000
    jpeg_quality: int = 90


def make_reader(source: str, root: str):
    """The reader of ``source`` (from :data:`egotraj_builders.registry.READERS`) for the raw root."""
    from egotraj_builders.registry import READERS

    return READERS.resolve(source)(root)


def pipeline_config(cfg: BuildConfig, reader, task: ClipTask):
    """The pipeline config of one task: the preset, the source's defaults, its oracles, the user's overrides."""
    from egotraj_builders.config import load_config

    over = dict(reader.STAGES)
    if task.sidecar:
        over.update(reader.SIDECAR_STAGES)
    over.update(cfg.overrides or {})
    return load_config(cfg.preset, over)


def process_clip(task: ClipTask, reader, cfg: BuildConfig) -> dict:
    """Load, extract and turn one task into ``{"record": ...}`` or ``{"failed": {"stage", "reason"}}``."""
    from egotraj_builders.pipeline import extract
    from egotraj_builders.records import make_record

    pcfg = pipeline_config(cfg, reader, task)
    res = extract(reader.load_clip(task), pcfg)
    if res.dropped is not None:
        return {"failed": {"stage": res.dropped.stage, "reason": res.dropped.reason}}
    return {"record": make_record(task, res, pcfg, jpeg_quality=cfg.jpeg_quality)}


_READERS: dict[tuple[str, str], object] = {}


def process_task(task: ClipTask, root: str, work: str, cfg: BuildConfig) -> str:
    """Process one clip and commit its result atomically under ``work``; return ``"ok"`` or ``"failed"``.

    The same function runs in the local process pool and on Ray.
    """
    import open3d as o3d

    o3d.utility.set_max_threads(1)  # one clip per core; multi-threaded reductions would break byte-identity
    out_dir = Path(work) / task.split
    out_dir.mkdir(parents=True, exist_ok=True)
    done, failed = out_dir / f"{task.key}.tar", out_dir / f"{task.key}.fail.json"
    if done.exists() or failed.exists():
        return "ok" if done.exists() else "failed"
    reader = _READERS.get((task.source, root)) or _READERS.setdefault((task.source, root),
                                                                     make_reader(task.source, root))
    try:
        result = process_clip(task, reader, cfg)
    except Exception as e:  # one bad clip must not stop a build: record it, named
        from egotraj_builders.pipeline import StageError

        stage = e.stage if isinstance(e, StageError) else "error"
        result = {"failed": {"stage": stage, "reason": str(e) if isinstance(e, StageError)
                             else f"{type(e).__name__}: {e}"}}
    if "failed" in result:
        _atomic_write(failed, json.dumps({"key": task.key, "split": task.split, "source": task.source,
                                          **result["failed"]}, sort_keys=True).encode())
        return "failed"
    _write_sample_tar(done, to_sample(result["record"]))
    return "ok"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _write_sample_tar(path: Path, sample: dict) -> None:
    import webdataset as wds

    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f, wds.TarWriter(f, mtime=0, user="", group="", mode=0o644) as w:
        w.write({k: (v if k == "__key__" else encode_member(k, v)) for k, v in sample.items()})
    os.replace(tmp, path)


def run_tasks(tasks: list[ClipTask], root: str, work: Path, cfg: BuildConfig, *, workers: int = 1,
              executor: str = "local", desc: str = "clips") -> dict[str, int]:
    """Process every task (skipping committed ones) with a local process pool or Ray."""
    todo = [t for t in tasks if not ((work / t.split / f"{t.key}.tar").exists()
                                     or (work / t.split / f"{t.key}.fail.json").exists())]
    counts = {"ok": 0, "failed": 0, "skipped": len(tasks) - len(todo)}
    bar = tqdm(total=len(todo), desc=desc, unit="clip")
    if executor == "ray":
        from egotraj_builders.executors import run_ray

        for status in run_ray(process_task, todo, str(root), str(work), cfg, workers):
            counts[status] += 1
            bar.update()
    elif workers <= 1:
        for t in todo:
            counts[process_task(t, str(root), str(work), cfg)] += 1
            bar.update()
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
            futs = [pool.submit(process_task, t, str(root), str(work), cfg) for t in todo]
            for f in as_completed(futs):
                counts[f.result()] += 1
                bar.update()
    bar.close()
    return counts


def assemble(out: Path, work: Path, maxcount: int) -> dict[str, dict]:
    """Write ``data/<split>-%05d.tar`` from the committed per-clip tars, in sorted key order."""
    import webdataset as wds

    staging = out / ".work" / "assemble"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    splits = {}
    for split in SPLIT_ORDER:
        files = sorted((work / split).glob("*.tar")) if (work / split).exists() else []
        if not files:
            continue
        pattern = str(staging / f"{split}-%05d.tar")
        with wds.ShardWriter(pattern, maxcount=maxcount, verbose=0, mtime=0, user="", group="", mode=0o644) as sink:
            for f in tqdm(files, desc=f"shards {split}", unit="sample", leave=False):
                for s in iter_samples(f):
                    sink.write({k: v for k, v in s.items() if k != "__url__"})
        splits[split] = {"num_examples": len(files)}
    data = out / "data"
    data.mkdir(parents=True, exist_ok=True)
    for old in data.glob("*.tar"):
        old.unlink()
    for f in sorted(staging.glob("*.tar")):
        os.replace(f, data / f.name)
    for split in splits:
        splits[split]["num_bytes"] = sum(p.stat().st_size for p in data.glob(f"{split}-*.tar"))
    return splits


def write_failures(out: Path, work: Path) -> int:
    rows = [json.loads(p.read_text()) for split in SPLIT_ORDER if (work / split).exists()
            for p in sorted((work / split).glob("*.fail.json"))]
    _atomic_write(out / "failures.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows).encode())
    return len(rows)


def build(out: str | Path, *, egoexo4d: str | Path | None = None, hot3d: str | Path | None = None,
          cfg: BuildConfig | None = None, workers: int = 1, executor: str = "local") -> dict:
    """Build (or resume) a dataset directory from the given raw roots; returns a summary."""
    from egotraj_builders.card import write_card
    from egotraj_builders.stats import write_stats

    from egotraj_data.shards import write_manifest

    cfg = cfg or BuildConfig()
    out = Path(out)
    work = out / ".work" / "clips"
    work.mkdir(parents=True, exist_ok=True)
    summary: dict = {"config": asdict(cfg)}
    for source, root in (("egoexo4d", egoexo4d), ("hot3d", hot3d)):
        if root is None:
            continue
        reader = make_reader(source, str(root))
        tasks = [t for ts in reader._split_generators().values() for t in ts]
        summary[source] = run_tasks(tasks, str(root), work, cfg, workers=workers, executor=executor,
                                    desc=f"{source} clips")
    splits = assemble(out, work, cfg.shard_maxcount)
    summary["failures"] = write_failures(out, work)
    summary["splits"] = splits
    write_stats(out)
    write_manifest(out)
    write_card(out, splits)
    return summary
