"""Loading throughput: samples/s through ``egotraj_data.load`` (Arrow), ``streaming=True`` and
``webdataset_pipeline``, against the bare cost of decoding the same members (bytes already in memory),
single process and with a 2-worker DataLoader, for full samples and for trajectory-only fields, and
through the Parquet ``trajectories`` config (map-style, batched and streaming, 1 process and 2 workers).

Writes a synthetic 2,000-sample dataset (448² JPEG, 448² 16-bit PNG depth, (8192, 6) cloud, (20, .)
trajectories) with the real shard writer, then measures. Run: ``python benchmarks/loader.py [--n 2000]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

TRAJ = ["positions", "rotvecs", "quaternions", "camera_poses"]


def make_dataset(root: Path, n: int) -> None:
    import cv2
    import webdataset as wds
    from egotraj_builders.card import write_card
    from egotraj_builders.parquet import write_trajectories

    from egotraj_data.records import encode_member, to_sample
    from egotraj_data.shards import write_manifest

    rng = np.random.default_rng(0)
    base = (rng.random((56, 56, 3)) * 255).astype(np.uint8)
    (root / "data").mkdir(parents=True)
    with wds.ShardWriter(str(root / "data" / "train-%05d.tar"), maxcount=250, verbose=0, mtime=0) as sink:
        for i in range(n):
            img = cv2.resize(np.roll(base, i, axis=1), (448, 448), interpolation=cv2.INTER_CUBIC)
            depth = (600 + 200 * np.sin(np.arange(448)[:, None] / 40.0 + i) + np.arange(448)[None]).astype(np.uint16)
            T = 20
            cam = np.tile(np.eye(4, dtype=np.float32), (T, 1, 1))
            rec = {"key": f"b_{i:06d}", "source": "synthetic", "split": "train", "scenario": "Cooking",
                   "take_uid": "t", "start_s": 0.0, "end_s": 1.0, "fps": 20.0, "action_description": "C lifts the cup.",
                   "action_normalized": "lifts the cup", "verb": "lift", "object_name": "cup", "is_rigid": True,
                   "fx": 300.0, "fy": 300.0, "cx": 223.5, "cy": 223.5, "width": 448, "height": 448,
                   "image": cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes(),
                   "depth": cv2.imencode(".png", depth)[1].tobytes(),
                   "mask": cv2.imencode(".png", (img[..., 0] > 128).astype(np.uint8) * 255)[1].tobytes(),
                   "points": rng.random((8192, 6), dtype=np.float32), "positions": rng.random((T, 3), dtype=np.float32),
                   "rotvecs": np.zeros((T, 3), np.float32), "quaternions": np.tile([0, 0, 0, 1.0], (T, 1)).astype(np.float32),
                   "init_bbox": np.zeros((8, 3), np.float32), "camera_poses": cam,
                   "reg_fitness": np.ones(T, np.float32), "reg_rmse": np.zeros(T, np.float32),
                   "track_kept": np.ones(T, np.float32), "seg_score": 1.0, "pipeline_version": "bench",
                   "backends": "{}", "params_hash": "0"}
            s = to_sample(rec)
            sink.write({k: (v if k == "__key__" else encode_member(k, v)) for k, v in s.items()})
    size = sum(p.stat().st_size for p in (root / "data").glob("*.tar"))
    splits = {"train": {"num_examples": n, "num_bytes": size}}
    trajectories = write_trajectories(root, splits)
    write_manifest(root)
    write_card(root, splits, trajectories)


def bare_samples(root: Path, traj_only: bool):
    from egotraj_data.shards import iter_samples

    keep = {"__key__", "meta.json"} | {f"{f}.npy" for f in TRAJ}
    out = []
    for p in sorted((root / "data").glob("*.tar")):
        for s in iter_samples(p):
            out.append({k: v for k, v in s.items() if not traj_only or k in keep})
    return out


class Bare:
    """Decode members that are already in memory: the floor for any loader."""

    def __init__(self, samples):
        self.samples = samples

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, i):
        from egotraj_data.records import from_sample

        return from_sample(self.samples[i])


def rate(iterable_fn, n) -> float:
    t0 = time.perf_counter()
    count = sum(1 for _ in iterable_fn())
    dt = time.perf_counter() - t0
    assert count == n, (count, n)
    return n / dt


def loader(ds, workers: int, iterable: bool):
    import torch

    if iterable:
        return torch.utils.data.DataLoader(ds, batch_size=None, num_workers=workers, collate_fn=lambda x: x)
    return torch.utils.data.DataLoader(ds, batch_size=None, num_workers=workers, collate_fn=lambda x: x,
                                       sampler=range(len(ds)))


class _Wds(__import__("torch").utils.data.IterableDataset):
    def __init__(self, root, columns):
        self.root, self.columns = root, columns

    def __iter__(self):
        import egotraj_data

        fields = None if self.columns is None else [c for c in self.columns if c != "key"]
        yield from egotraj_data.webdataset_pipeline(self.root, split="train", verify_checksums=False, fields=fields)


def _from_row(row):
    from egotraj_data.records import from_row

    return from_row(row)


def parquet_rows(root: Path, n: int, bare: dict[int, float]) -> list[tuple]:
    """The ``trajectories`` config: map-style per sample and batched, streaming, with 0 and 2 workers.

    Ratios are to the trajectory-only bare decode of the same worker count (the WebDataset members'
    floor): the Parquet config decodes no ``.npy`` or JSON at all, so it can beat that floor.
    """
    import torch

    import egotraj_data

    out = []
    ds = egotraj_data.load(root, split="train", config="trajectories")
    for workers in (0, 2):
        out.append(("parquet map", workers, bare[workers], rate(lambda: loader(ds, workers, False), n), float("nan")))
    t0 = time.perf_counter()
    for i in range(0, n, 64):
        ds.batch(i, min(n, i + 64))
    out.append(("parquet batched(64)", 0, bare[0], n / (time.perf_counter() - t0), float("nan")))
    for workers in (0, 2):
        s = egotraj_data.load(root, split="train", config="trajectories", streaming=True)
        def it(s=s, workers=workers):
            return torch.utils.data.DataLoader(s.hf, batch_size=None, num_workers=workers, collate_fn=_from_row)

        out.append(("parquet streaming", workers, bare[workers], rate(it, n), float("nan")))
    return out


def main() -> None:
    import egotraj_data

    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="egotraj-loader-")) / "ds"
    make_dataset(root, args.n)
    n = args.n
    rows = []
    for traj_only in (False, True):
        kind = "traj-only" if traj_only else "full"
        bare = Bare(bare_samples(root, traj_only))
        ds = egotraj_data.load(root, split="train")
        if traj_only:
            ds = ds.select_columns(TRAJ)
        cols = TRAJ + ["key"] if traj_only else None
        for workers in (0, 2):
            b = rate(lambda: loader(bare, workers, False), n)
            a = rate(lambda: loader(ds, workers, False), n)
            w = rate(lambda: loader(_Wds(root, cols), workers, True), n)
            rows.append((kind, workers, b, a, w))
        if traj_only:
            t0 = time.perf_counter()
            for i in range(0, n, 64):
                ds.batch(i, min(n, i + 64))
            rows.append((kind + " batched(64)", 0, rows[-2][2], n / (time.perf_counter() - t0), float("nan")))
        s = egotraj_data.load(root, split="train", streaming=True, fields=TRAJ if traj_only else None)
        one_proc_bare = next(r[2] for r in rows if r[0] == kind and r[1] == 0)
        rows.append((kind + " streaming", 0, one_proc_bare, rate(lambda: iter(s), n), float("nan")))
    rows += parquet_rows(root, n, {wk: b for kind, wk, b, *_ in rows if kind == "traj-only"})
    print(f"{n} samples, samples/s (ratio to bare decode in the same configuration)")
    print(f"{'fields':<22}{'workers':>8}{'bare':>9}{'load()':>16}{'webdataset':>16}")
    for kind, wk, b, a, w in rows:
        ws = f"{w:9.0f} ({w / b:.2f})" if np.isfinite(w) else ""
        print(f"{kind:<22}{wk:>8}{b:9.0f}{a:9.0f} ({a / b:.2f}){ws:>16}")


if __name__ == "__main__":
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    main()
