"""Build throughput: clips/s with 1 and 2 local workers on a synthetic Ego-Exo4D raw set (target >= 1.8x).

Run: ``python benchmarks/build.py [--takes 4] [--size 224]``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from egotraj_builders.build import BuildConfig, build
from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d
from egotraj_builders.synthetic.world import TakeConfig


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--takes", type=int, default=4)
    ap.add_argument("--size", type=int, default=224)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="egotraj-build-"))
    write_egoexo4d(tmp / "raw", args.takes, seed=0, config=replace(TakeConfig(width=args.size, height=args.size),
                                                                    threads=2), progress=False)
    rates = {}
    for workers in (1, 2):
        out = tmp / f"out{workers}"
        t0 = time.perf_counter()
        s = build(out, egoexo4d=tmp / "raw", cfg=BuildConfig(), workers=workers)
        dt = time.perf_counter() - t0
        n = s["egoexo4d"]["ok"] + s["egoexo4d"]["failed"]
        rates[workers] = n / dt
        print(f"{workers} worker(s): {n} clips in {dt:.1f} s = {rates[workers]:.2f} clips/s")
        shutil.rmtree(out)
    print(f"speed-up with 2 workers: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
