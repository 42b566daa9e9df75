"""Building the dataset: readers -> per-clip processing (resumable, parallel) -> shards, stats, card.

A build first resolves every source's pipeline config (the preset, the source reader's backends, the
synthetic sidecar's oracles where a raw set has one, the model checkpoints from the environment, the user's
overrides) and constructs each backend once: a missing checkpoint or endpoint stops the build before the
first clip, with one line saying what to set. Per-clip results are then committed under
``DATASET/.work/clips`` (see :mod:`egotraj_builders.work`) and reused only when nothing they depend on
changed; shards are assembled in sorted key order from the current tasks' results, so an interrupted and
resumed build and an uninterrupted one give byte-identical shards.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

from egotraj_builders.readers.common import ClipTask
from egotraj_builders.work import WorkDir, atomic_write, die_with_parent, fingerprint
from tqdm import tqdm

from egotraj_data.errors import EgoTrajError
from egotraj_data.shards import iter_samples

SPLIT_ORDER = ("train", "validation", "test")
_DATASET_FILES = ("README.md", "manifest.json", "stats.json", "failures.jsonl", "data", "trajectories", "plots", ".work")


class BuildError(EgoTrajError, ValueError):
    """The build cannot start (configuration, output directory); nothing was processed."""


@dataclass(frozen=True)
class BuildConfig:
    """What to build with: a preset name, stage overrides as in ``--backends``, reader options, shard layout.

    Each source's reader names its default backends (``STAGES``), and the oracles it uses when the raw set
    carries the synthetic ground-truth sidecar (``SIDECAR_STAGES``); ``overrides`` win over both.
    ``readers``: per source, keyword arguments of its reader (e.g. ``{"hot3d": {"min_displacement_m": 0.05}}``).
    """

    preset: str = "egotraj"
    overrides: dict | None = None
    shard_maxcount: int = 1000
    jpeg_quality: int = 90
    readers: dict = field(default_factory=dict)
    plots: bool = True  # the card's example pictures (plots/example_<split>.png)


def make_reader(source: str, root: str, params: dict | None = None):
    """The reader of ``source`` (from :data:`egotraj_builders.registry.READERS`) for the raw root."""
    from egotraj_builders.registry import READERS

    return READERS.resolve(source)(root, **(params or {}))


def pipeline_config(cfg: BuildConfig, reader, sidecar: bool):
    """A source's pipeline config: the preset, the reader's backends, the sidecar's oracles, the overrides.

    ``overrides`` may hold a section per source (``egoexo4d: {segment: ...}``) that applies to that source only,
    after the overrides for all.
    """
    from egotraj_builders.config import load_config
    from egotraj_builders.model_refs import with_env_defaults
    from egotraj_builders.registry import READERS

    over = dict(reader.STAGES)
    if sidecar:
        over.update(reader.SIDECAR_STAGES)
    user = dict(cfg.overrides or {})
    sections = {s: user.pop(s) for s in READERS.names() if s in user}
    over.update(user)
    over.update(sections.get(reader.SOURCE) or {})
    return load_config(cfg.preset, with_env_defaults(over))


def preflight(pcfg, where: str) -> None:
    """Construct every backend of ``pcfg`` once (each checks its checkpoints, endpoint, files); ``BuildError``."""
    from egotraj_builders.registry import REGISTRIES

    for stage, sc in pcfg.stages().items():
        try:
            REGISTRIES[stage].create(sc.backend, sc.params)
        except Exception as e:
            raise BuildError(f"{where}: stage '{stage}' backend '{sc.backend}': {e}") from None


def attach_truth(clip, task: ClipTask, reader):
    """The clip with the synthetic sidecar's truth, mapped into its frames by the reader's own rectifier."""
    from dataclasses import replace

    from egotraj_builders.synthetic.sidecar import Sidecar

    sc = Sidecar(task.sidecar)
    return replace(clip, truth=sc.truth(clip.frames, sc.action_near(task.timestamp), reader.rectifier(task)))


def process_clip(task: ClipTask, reader, pcfg, cfg: BuildConfig) -> dict:
    """Load, extract and turn one task into ``{"record": ...}`` or ``{"failed": {"stage", "reason"}}``."""
    from egotraj_builders.pipeline import StageError, extract
    from egotraj_builders.records import make_record

    try:
        clip = reader.load_clip(task)
        if task.sidecar and any(sc.backend == "oracle" for sc in pcfg.stages().values()):
            clip = attach_truth(clip, task, reader)
        res = extract(clip, pcfg)
    except StageError as e:
        return {"failed": {"stage": e.stage, "reason": str(e)}}
    except Exception as e:  # one bad clip must not stop a build: record it, named
        return {"failed": {"stage": "read", "reason": f"{type(e).__name__}: {e}"}}
    if res.dropped is not None:
        return {"failed": {"stage": res.dropped.stage, "reason": res.dropped.reason}}
    return {"record": make_record(task, res, pcfg, jpeg_quality=cfg.jpeg_quality)}


_READERS: dict[tuple[str, str], object] = {}


def process_task(task: ClipTask, root: str, work: str, cfg: BuildConfig, fp: str) -> str:
    """Process one clip and commit its result under ``work``; return ``"ok"`` or ``"failed"`` (any executor)."""
    import open3d as o3d

    o3d.utility.set_max_threads(1)  # one clip per core; multi-threaded reductions would break byte-identity
    key = (task.source, root)
    if key not in _READERS:
        _READERS[key] = make_reader(task.source, root, cfg.readers.get(task.source))
    reader = _READERS[key]
    return WorkDir(Path(work)).commit(task, fp, process_clip(task, reader, pipeline_config(cfg, reader,
                                                                                            bool(task.sidecar)), cfg))


def run_tasks(tasks: list[ClipTask], fps: list[str], root: str, work: WorkDir, cfg: BuildConfig, *,
              workers: int = 1, executor: str = "local", desc: str = "clips") -> dict[str, int]:
    """Process every task whose committed result is missing or stale, with a local process pool or Ray."""
    todo = [(t, f) for t, f in zip(tasks, fps) if work.status(t, f) is None]
    counts = {"ok": 0, "failed": 0, "reused": len(tasks) - len(todo)}
    bar = tqdm(total=len(todo), desc=desc, unit="clip")
    args = [(t, str(root), str(work.root), cfg, f) for t, f in todo]
    if executor == "ray":
        from egotraj_builders.executors import run_ray

        results = run_ray(process_task, args, workers)
    elif workers <= 1:
        results = (process_task(*a) for a in args)
    else:
        results = _pool(args, workers)
    for status in results:
        counts[status] += 1
        bar.update()
    bar.close()
    return counts


def _pool(args: list, workers: int):
    """The local process pool.

    Workers are spawned (fresh interpreters: forking a parent that runs threads, as torch's or an HTTP server's,
    can deadlock the child) and die with the build process.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        for f in as_completed([pool.submit(process_task, *a) for a in args]):
            yield f.result()


def assemble(out: Path, work: WorkDir, tasks: list[ClipTask], maxcount: int) -> dict[str, dict]:
    """Write ``data/<split>-%05d.tar`` from the current tasks' committed samples, in sorted key order."""
    import webdataset as wds

    staging = out / ".work" / "assemble"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    splits = {}
    for split in SPLIT_ORDER:
        files = sorted(p for p in (work.paths(t)[0] for t in tasks if t.split == split) if p.exists())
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


def claim_output(out: Path, sources: dict[str, str], overwrite: bool) -> None:
    """Claim ``out`` for this build.

    Make ``out`` this build's: empty, or a dataset earlier built from the same sources (resume); with
    ``overwrite`` another dataset's files there are removed first; otherwise ``BuildError``.
    """
    marker = out / ".work" / "build.json"
    if out.exists() and any(out.iterdir()):
        mine = marker.exists() and json.loads(marker.read_text()).get("sources") == sources
        if not mine and not overwrite:
            what = (f"a dataset built from {json.loads(marker.read_text()).get('sources')}" if marker.exists()
                    else "files that are not an egotraj build's")
            raise BuildError(f"{out}: holds {what}; this build is from {sources}. Choose another --out, or pass "
                             "--overwrite to replace it")
        if not mine:
            for name in _DATASET_FILES:
                p = out / name
                shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    marker.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(marker, json.dumps({"sources": sources}, sort_keys=True).encode())


def build(out: str | Path, *, egoexo4d: str | Path | None = None, hot3d: str | Path | None = None,
          cfg: BuildConfig | None = None, workers: int = 1, executor: str = "local", overwrite: bool = False) -> dict:
    """Build (or resume) a dataset directory from the given raw roots; returns a summary."""
    from egotraj_builders.card import write_card, write_examples
    from egotraj_builders.parquet import write_trajectories
    from egotraj_builders.stats import write_stats

    from egotraj_data.shards import write_manifest

    cfg = cfg or BuildConfig()
    out = Path(out)
    roots = {s: str(Path(r).resolve()) for s, r in (("egoexo4d", egoexo4d), ("hot3d", hot3d)) if r is not None}
    plans = {s: _plan(s, r, cfg) for s, r in roots.items()}  # every config checked before anything is written
    claim_output(out, roots, overwrite)
    work = WorkDir(out / ".work" / "clips")
    summary: dict = {"config": asdict(cfg)}
    all_tasks: list[ClipTask] = []
    for source, (tasks, fps, skipped) in plans.items():
        summary[source] = {**run_tasks(tasks, fps, roots[source], work, cfg, workers=workers, executor=executor,
                                       desc=f"{source} clips"), "skipped": skipped}
        all_tasks += tasks
    summary["pruned"] = work.prune(all_tasks)
    splits = assemble(out, work, all_tasks, cfg.shard_maxcount)
    failures = work.failures(all_tasks)
    atomic_write(out / "failures.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in failures).encode())
    summary.update(failures=len(failures), splits=splits, trajectories=write_trajectories(out, splits))
    if cfg.plots:
        write_examples(out, splits)
    write_stats(out)
    write_manifest(out)
    write_card(out, splits, summary["trajectories"])
    return summary


def _plan(source: str, root: str, cfg: BuildConfig):
    """A source's tasks, their fingerprints and what the reader skipped; its configs checked (preflight)."""
    reader = make_reader(source, root, cfg.readers.get(source))
    tasks = [t for ts in reader._split_generators().values() for t in ts]
    configs = {}
    for sidecar in sorted({bool(t.sidecar) for t in tasks} or {False}):  # checked even without tasks
        pcfg = pipeline_config(cfg, reader, sidecar)
        preflight(pcfg, f"{source} ({'synthetic sidecar' if sidecar else 'real data'})")
        configs[sidecar] = f"{pcfg.params_hash()}/jpeg{cfg.jpeg_quality}"  # all a sample's bytes depend on
    return tasks, [fingerprint(t, configs[bool(t.sidecar)]) for t in tasks], dict(getattr(reader, "skipped", {}))
