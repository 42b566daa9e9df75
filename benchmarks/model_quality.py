"""Model quality on the synthetic world: the Seq2Seq baseline against the text-blind baselines.

Trajectories come straight from the synthetic motions (ground truth; the verb decides the shape), the
first frame rendered at 64². Prints Tab. 3 (test split) for Seq2Seq, "object stays still" and "mean
training trajectory", Tab. 5 (best-of-1/3/10), and a data-scaling run over training fractions
1.0/0.5/0.1/0.05/0.01 with a PNG plot. Targets: Seq2Seq ADE >= 30 % lower than the better text-blind
baseline; best-of-10 below best-of-1.

Run: ``python benchmarks/model_quality.py [--train 1200 --test 100 --epochs 15] [--plot scaling.png]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    from egotraj_models.baselines import MeanTrajectoryBaseline, StillBaseline
    from egotraj_models.cli import ground_truth
    from egotraj_models.evaluate import format_table3, format_table5, table3_row, table5_row
    from egotraj_models.seq2seq_train import Seq2SeqRunner
    from egotraj_models.synthetic_records import synthetic_records
    from egotraj_models.train import Recipe, train

    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=int, default=1200)
    ap.add_argument("--test", type=int, default=100)
    ap.add_argument("--epochs", type=float, default=15)
    ap.add_argument("--plot", type=Path, default=Path("benchmarks/model_scaling.png"))
    ap.add_argument("--no-scaling", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    train_recs = synthetic_records(args.train, seed=10)
    test_recs = synthetic_records(args.test, seed=20, split="test")
    val_recs = train_recs[-32:]
    print(f"{len(train_recs)} train / {len(test_recs)} test trajectories in {time.perf_counter() - t0:.0f} s")
    gts = ground_truth(test_recs, 20)
    work = Path(tempfile.mkdtemp(prefix="egotraj-mq-"))

    def fit(fraction: float) -> tuple[Path, float]:
        n = max(8, int(round(fraction * len(train_recs))))
        recipe = Recipe(model="seq2seq", data="synthetic", output_dir=str(work / f"f{fraction}"), epochs=args.epochs)
        t = time.perf_counter()
        out = train(recipe, train_records=train_recs[:n], val_records=val_recs)
        return out, (time.perf_counter() - t)

    out, dt = fit(1.0)
    steps = int(np.ceil(len(train_recs) / 8) * args.epochs)
    print(f"Seq2Seq trained in {dt:.0f} s ({steps * 8 / dt:.0f} samples/s on CPU)")
    runner = Seq2SeqRunner.load(out)
    greedy = [p[0] for p in runner.predict(test_recs)]
    sampled = runner.predict(test_recs, samples=10, sample=True)
    train_gts = ground_truth(train_recs, 20)
    rows = {"Seq2Seq (greedy)": table3_row(greedy, gts, test_recs)}
    for base in (StillBaseline(), MeanTrajectoryBaseline().fit(train_gts)):
        rows[base.name] = table3_row([base.predict(g[0, :3], len(g)) for g in gts], gts, test_recs)
    print("\nTab. 3 (test; metres, 2D image-normalised, GD radians)")
    print(format_table3(rows))
    t5 = {"Seq2Seq": table5_row(sampled, gts)}
    print("\nTab. 5 (best-of-N ADE, metres)")
    print(format_table5(t5))
    best_base = min(rows["still"]["ade"], rows["mean_training_trajectory"]["ade"])
    print(f"\nSeq2Seq ADE {rows['Seq2Seq (greedy)']['ade']:.4f} vs best text-blind {best_base:.4f}: "
          f"{100 * (1 - rows['Seq2Seq (greedy)']['ade'] / best_base):.0f} % lower (target >= 30 %)")
    if args.no_scaling:
        return
    fractions = (1.0, 0.5, 0.1, 0.05, 0.01)
    ades = [rows["Seq2Seq (greedy)"]["ade"]]
    for f in fractions[1:]:
        o, _ = fit(f)
        r = Seq2SeqRunner.load(o)
        ades.append(table3_row([p[0] for p in r.predict(test_recs)], gts, test_recs)["ade"])
    print("\ndata scaling (test ADE, metres): " + ", ".join(f"{f:g}: {a:.4f}" for f, a in zip(fractions, ades)))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    n = [max(8, int(round(f * len(train_recs)))) for f in fractions]
    ax.plot(n, ades, "o-", label="Seq2Seq")
    ax.axhline(rows["still"]["ade"], ls="--", c="grey", label="object stays still")
    ax.axhline(rows["mean_training_trajectory"]["ade"], ls=":", c="k", label="mean training trajectory")
    ax.set_xscale("log")
    ax.set_xlabel("training trajectories")
    ax.set_ylabel("test ADE (m)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.plot, dpi=120)
    print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
