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

import numpy as np
from egotraj_builders.readers.common import ClipTask
from tqdm import tqdm

from egotraj_data.records import encode_member, to_sample
from egotraj_data.shards import iter_samples

SPLIT_ORDER = ("train", "validation", "test")


@dataclass(frozen=True)
class BuildConfig:
    """What to build with. ``backends`` is a preset name; ``overrides`` a stage dict as in ``--backends``.

    ``auto`` chooses the oracle depth / mask / localisation / description backends when the raw set
    carries the synthetic ground-truth sidecar, and the model backends otherwise.
    """

    preset: str = "egotraj"
    overrides: dict | None = None
    localize: str = "auto"  # auto | oracle | window | motion | llm
    describe: str = "auto"  # HOT3D descriptions: auto | oracle | llm
    shard_maxcount: int = 1000
    jpeg_quality: int = 90
    n_points: int = 8192


def make_reader(source: str, root: str):
    if source == "egoexo4d":
        from egotraj_builders.readers.egoexo4d import EgoExo4DReader

        return EgoExo4DReader(root)
    if source == "hot3d":
        from egotraj_builders.readers.hot3d import Hot3DClipsReader

        return Hot3DClipsReader(root)
    raise KeyError(f"unknown source {source!r}; known: egoexo4d, hot3d")


def slice_clip(clip, sel: np.ndarray):
    """The clip restricted to frames ``sel`` (indices into it), extras included."""
    from egotraj_builders.clip import Clip

    T = clip.n_frames
    extras = {k: (v[sel] if isinstance(v, np.ndarray) and v.ndim and len(v) == T else v) for k, v in clip.extras.items()}
    if "gt_instances" in extras:
        extras["gt_mask"] = extras["gt_instances"][0] == extras["gt_object_instance"]
    return Clip(clip.rgb[sel], clip.K, None if clip.depth is None else clip.depth[sel], clip.mask if sel[0] == 0
                else None, clip.meta, None if clip.camera_poses is None else clip.camera_poses[sel],
                None if clip.frames is None else clip.frames[sel], clip.root, extras)


def _span(clip, task: ClipTask, how: str) -> tuple[float, float]:
    times = clip.extras["times"]
    if how == "auto":
        how = "oracle" if "gt_span" in clip.extras else "llm"
    if how == "oracle":
        if "gt_span" not in clip.extras:
            raise ValueError("localisation 'oracle' needs the synthetic ground-truth sidecar")
        return clip.extras["gt_span"]
    from egotraj_builders.registry import LOCALIZE

    return LOCALIZE.create(how).localize(task.timestamp, clip.rgb, times, task.text, task.object_name)


def _localize(clip, task: ClipTask, how: str):
    start, end = _span(clip, task, how)
    times = clip.extras["times"]
    sel = np.flatnonzero((times >= start - 1e-6) & (times <= end + 1e-6))
    if len(sel) < 2:
        raise ValueError(f"localised span [{start:.2f}, {end:.2f}] s holds fewer than 2 frames")
    return slice_clip(clip, sel)


def _pipeline_config(cfg: BuildConfig, clip):
    from egotraj_builders.config import load_config

    over = {}
    if "gt_depth" in clip.extras:  # the synthetic sidecar: oracles
        over = {"segment": {"backend": "oracle"}, "depth": {"backend": "oracle"}}
    over.update(cfg.overrides or {})
    return load_config(cfg.preset, over)


def process_egoexo4d(task: ClipTask, reader, cfg: BuildConfig) -> dict:
    from egotraj_builders.pipeline import extract
    from egotraj_builders.records import make_record

    clip = _localize(reader.load_clip(task), task, cfg.localize)
    pcfg = _pipeline_config(cfg, clip)
    res = extract(clip, pcfg)
    if res.dropped is not None:
        return {"failed": {"stage": res.dropped.stage, "reason": res.dropped.reason}}
    traj = {"positions": res.positions, "rotvecs": res.rotvecs, "quaternions": res.quaternions,
            "camera_poses": res.camera_poses}
    depth = clip.extras.get("gt_depth", clip.depth)
    return {"record": make_record(task, clip, traj, depth0=depth[0], mask=res.mask, points=res.points,
                                  init_bbox=res.init_bbox, quality=res.quality, seg_score=res.seg_score,
                                  object_name=res.object_name, is_rigid=res.is_rigid, text=task.text,
                                  backends=pcfg.backend_names(), params_hash=pcfg.params_hash(), split=task.split,
                                  jpeg_quality=cfg.jpeg_quality)}


def process_hot3d(task: ClipTask, reader, cfg: BuildConfig) -> dict:
    from egotraj_builders.pipeline import _object_cloud, _sample_cloud
    from egotraj_builders.records import make_record
    from egotraj_builders.registry import DEPTH
    from egotraj_builders.stages.poses import trajectory_from_poses
    from egotraj_builders.stages.rotation import minimal_bbox

    clip = reader.load_clip(task)
    how = cfg.describe if cfg.describe != "auto" else ("oracle" if "gt_action" in clip.extras else "llm")
    if how == "oracle":
        text = clip.extras["gt_action"]["text"]
        clip = _localize(clip, task, "oracle")
    else:
        from egotraj_builders.llm import ChatClient, describe_hot3d

        text, start, end = describe_hot3d(ChatClient.from_env(), clip.rgb, clip.extras["times"], task.object_name)
        times = clip.extras["times"]
        clip = slice_clip(clip, np.flatnonzero((times >= start) & (times <= end)))
    pcfg = _pipeline_config(cfg, clip)
    depth = DEPTH.create(pcfg.depth.backend, pcfg.depth.params).estimate(clip)
    mask = clip.extras.get("gt_mask", clip.mask)
    if mask is None or not mask.any():
        return {"failed": {"stage": "segment", "reason": "no object mask in the first frame"}}
    pts, rgb = _object_cloud(clip, depth[0], mask)
    if len(pts) < 10:
        return {"failed": {"stage": "depth", "reason": f"only {len(pts)} object pixels with depth"}}
    traj = trajectory_from_poses(clip.extras["T_world_camera"], clip.extras["T_world_object"], pts.mean(0))
    T = len(traj["positions"])
    backends = {**pcfg.backend_names(), "trajectory": "hot3d_ground_truth", "describe": how}
    return {"record": make_record(task, clip, traj, depth0=depth[0], mask=mask,
                                  points=_sample_cloud(pts, rgb, cfg.n_points), init_bbox=minimal_bbox(pts),
                                  quality={"reg_fitness": np.ones(T), "reg_rmse": np.zeros(T),
                                           "track_kept": np.ones(T)}, seg_score=1.0,
                                  object_name=task.object_name, is_rigid=True, text=text, backends=backends,
                                  params_hash=pcfg.params_hash(), split=task.split, jpeg_quality=cfg.jpeg_quality)}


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
        result = (process_egoexo4d if task.source == "egoexo4d" else process_hot3d)(task, reader, cfg)
    except Exception as e:  # one bad clip must not stop a build: record it, named
        result = {"failed": {"stage": "error", "reason": f"{type(e).__name__}: {e}"}}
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
    from egotraj_builders.stats import write_manifest, write_stats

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
