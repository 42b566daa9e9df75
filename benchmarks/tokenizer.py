"""Tokenizer and metrics throughput on one core: 1 M poses x 6 dims.

Prints values/s for ``TrajectoryTokenizer.encode`` / ``decode`` against ``np.digitize`` measured in the
same run (the ratio is what to compare across machines), and metrics throughput in trajectories/s.
Run: ``python benchmarks/tokenizer.py`` (set ``OMP_NUM_THREADS=1`` for a strict single core).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time

import numpy as np
from egotraj_models import TrajectoryTokenizer

from egotraj_data import metrics


def best_of(fn, repeats=7):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    rng = np.random.default_rng(0)
    poses = rng.normal(0, [0.2, 0.2, 0.3, 1, 1, 1], size=(1_000_000, 6))
    n_vals = poses.size
    tok = TrajectoryTokenizer(256).fit(poses[:100_000])
    ids = tok.encode(poses)
    edges = [np.linspace(lo, hi, 257)[1:-1] for lo, hi in tok.bounds]

    def digitize():
        return np.stack([np.digitize(poses[:, d], edges[d]) for d in range(6)], axis=1)

    assert np.array_equal(digitize(), ids) or (np.abs(digitize() - ids).max() <= 1)
    t_dig = best_of(digitize)
    t_enc = best_of(lambda: tok.encode(poses))
    t_dec = best_of(lambda: tok.decode(ids))
    print(f"values: {n_vals:,} (1 M poses x 6 dims), one core")
    print(f"np.digitize       {n_vals / t_dig / 1e6:8.1f} M values/s   (1.00x)")
    print(f"encode            {n_vals / t_enc / 1e6:8.1f} M values/s   ({t_dig / t_enc:.2f}x digitize)")
    print(f"decode            {n_vals / t_dec / 1e6:8.1f} M values/s   ({t_dig / t_dec:.2f}x digitize)")
    err = np.abs(tok.decode(tok.encode(poses)) - poses)
    inside = np.all((poses >= tok.bounds[:, 0]) & (poses <= tok.bounds[:, 1]), axis=1)
    print(f"max in-range error / half bin: {(err[inside] / (tok.bin_width / 2)).max():.4f}")

    B, T = 10_000, 20
    gt = rng.normal(size=(B, T, 6))
    pred = gt + rng.normal(0, 0.05, size=gt.shape)
    for name, fn in [("ade", metrics.ade), ("fde", metrics.fde), ("geodesic", metrics.geodesic_distance)]:
        t = best_of(lambda fn=fn: fn(pred, gt), repeats=3)
        print(f"metrics.{name:<9} {B / t:12,.0f} trajectories/s  (T={T})")


if __name__ == "__main__":
    main()
