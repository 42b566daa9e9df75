"""Model quality on the synthetic world: every model family on the same data, in the paper's tables.

Trajectories come straight from the synthetic motions (ground truth), first frame rendered at 64², with
grounded descriptions (``TakeConfig.directed``: "to the left", "clockwise", "towards himself" decide the
direction). Training: 1,200 takes of every verb plus 600 drawn from the rotation verbs (flip, pour,
rotate) and 400 "move" takes (whose four directions are otherwise 1 take in 50 each); test: 150 takes of every verb ("all verbs") and 150 of the rotation verbs ("rotation"), seeds
disjoint from training. Every family trains on the same records:

- Seq2Seq (the paper's appendix baseline; 6D rotation features) and USST (Tab. 4; image + initial pose, no
  text), at their recipe sizes;
- tiny randomly initialised BLIP-2, LLaVA, Qwen2-VL, VILA (and VILA + depth as a second image), PointLLM-style
  and MiniGPT-3D-style (the two-stage schedule) models with trajectory tokens: the code path of each Tab. 3
  row at CPU size, trained from scratch for minutes; their figures say the path learns, not how the
  pretrained models rank;
- "object stays still" and "mean training trajectory" (text-blind).

Prints Tab. 3 on both test sets, the per-verb-family breakdown (ADE, GD and GD / still), Tab. 5 (best-of-N
for every family), the paired-description test (share of predictions that move the object the way "to the
left" / "to the right" / "forward" / "closer" says) and a data-scaling run of Seq2Seq with a PNG plot.
Targets: Seq2Seq ADE >= 40 % below the better text-blind baseline (all verbs); GD <= 0.8 x "still" on the
rotation set and for each of its verbs. Checkpoints are kept by a disjoint validation set (48 takes, seeds
13-14) on ADE and GD relative to "still" (``evaluate.relative_to_still``).

Run: ``python benchmarks/model_quality.py [--families seq2seq,usst,...] [--epochs 15 --vlm-epochs 4]``
(``--load seq2seq=DIR`` evaluates a checkpoint an earlier run trained on the same records instead).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROTATION_VERBS = ("flip", "pour", "rotate")
VLM_FAMILIES = ("blip2", "llava", "qwen2_vl", "vila", "vila-depth", "pointllm", "minigpt3d")
ALL = ("seq2seq", "usst", *VLM_FAMILIES)


def _data(args):
    from egotraj_models.synthetic_records import synthetic_records

    t0 = time.perf_counter()
    train = synthetic_records(args.train, seed=10) + synthetic_records(args.train // 2, seed=11, verbs=ROTATION_VERBS)
    if args.move_extra:  # class balance: "to the left / right / forward / closer" is 1 take in 50 otherwise
        train += synthetic_records(args.move_extra, seed=12, verbs=("move",))
    val = synthetic_records(32, seed=13, split="validation") + synthetic_records(16, seed=14, split="validation",
                                                                               verbs=ROTATION_VERBS)
    tests = {"all verbs": synthetic_records(args.test, seed=20, split="test"),
             "rotation": synthetic_records(args.test, seed=21, split="test", verbs=ROTATION_VERBS)}
    print(f"{len(train)} train / {', '.join(f'{len(v)} {k}' for k, v in tests.items())} test trajectories "
          f"in {time.perf_counter() - t0:.0f} s")
    return train, val, tests


def _vlm_source(family: str, train_records, work: Path, hidden: int) -> tuple[Path, dict]:
    """A tiny random model of ``family`` saved as a checkpoint directory, and the recipe fields it needs."""
    from egotraj_models.adapter import PROMPT
    from egotraj_models.tiny import tiny_point_lm, tiny_text_tokenizer, tiny_vlm, write_tiny_vila_release

    corpus = [PROMPT.format(text=r["action_normalized"]) for r in train_records[:400]]
    tok = tiny_text_tokenizer(corpus, vocab_size=400)
    src = work / f"src-{family}"
    if family.startswith("vila"):
        write_tiny_vila_release(src, tok, hidden=hidden, vision_hidden=hidden, image_size=32)
        return src, {"depth": family == "vila-depth"}
    if family in ("pointllm", "minigpt3d"):
        model = tiny_point_lm(tok, hidden=hidden)
        model.lm.save_pretrained(src)
        tok.save_pretrained(src)
        if family == "pointllm":
            return src, {"visual": "points"}
        stages = [{"epochs": 2, "train": ["projector", "embeddings"], "warmup_epochs": 0.5},
                  {"epochs": None, "train": ["projector", "llm"], "warmup_epochs": 0.5,
                   "lora": {"r": 8, "lora_alpha": 16, "target_modules": ["q_proj", "k_proj", "v_proj"]}}]
        return src, {"visual": "points", "stages": stages}
    model, improc = tiny_vlm(family, tok, hidden=hidden, image_size=32, vision_hidden=hidden)
    for obj in (model, tok, improc):
        obj.save_pretrained(src)
    return src, {}


def _train(family: str, train_records, val, work: Path, args) -> tuple[Path, float]:
    from egotraj_models.train import Recipe, train

    t = time.perf_counter()
    if family in ("seq2seq", "usst"):
        recipe = Recipe.load(f"models/recipes/{family}.yaml", data="synthetic", output_dir=str(work / family),
                             epochs=args.epochs)
    else:
        src, extra = _vlm_source(family, train_records, work, args.hidden)
        stages = extra.pop("stages", None)
        if stages:
            stages[1]["epochs"] = max(1.0, args.vlm_epochs - stages[0]["epochs"])
        recipe = Recipe(model=str(src), data="synthetic", output_dir=str(work / family), epochs=args.vlm_epochs,
                        batch_size=16, warmup_epochs=1, lr_llm=1e-3, lr_other=1e-3, n_bins=256, eval_samples=32,
                        freeze_vision=False, stages=stages, initial_pose=True, **extra)  # random init: no tower to keep
    out = train(recipe, train_records=train_records, val_records=val)
    return out, time.perf_counter() - t


def _predict(out: Path, records, samples: int):
    from egotraj_models.cli import model_predictions

    return model_predictions(out, records, samples=samples, top_p=0.9, max_steps=20)


def _table(tests, preds_by_model, gts, title_rows):
    from egotraj_models.evaluate import format_table3, table3_row

    rows = {}
    for name in title_rows:
        rows[name] = {t: table3_row(preds_by_model[name][t], gts[t], tests[t]) for t in tests}
    for t in tests:
        print(f"\nTab. 3, {t} test ({len(tests[t])}; metres, 2D image-normalised, GD radians)")
        print(format_table3({n: r[t] for n, r in rows.items()}))
    return rows


def _verb_gd(preds, gts, records, verb: str) -> float:
    """GD (rad) of ``preds`` over the records whose motion is ``verb``."""
    from egotraj_models.evaluate import table3_row

    idx = [i for i, r in enumerate(records) if r["motion"] == verb]
    return table3_row([preds[i] for i in idx], [gts[i] for i in idx], [records[i] for i in idx])["gd"]


def _families(tests, preds_by_model, gts):
    from egotraj_models.evaluate import VERB_FAMILIES, by_family

    print("\nper verb family (both test sets pooled): ADE m / GD rad (GD / still)")
    pooled = [r for t in tests for r in tests[t]]
    pg = [g for t in tests for g in gts[t]]
    fams = [f for f in VERB_FAMILIES if any(r["motion"] in VERB_FAMILIES[f] for r in pooled)]
    print(f"{'model':<26}" + "".join(f"{f:>26}" for f in fams))
    still = by_family([p for t in tests for p in preds_by_model["still"][t]], pg, pooled)
    out = {}
    for name, per in preds_by_model.items():
        res = by_family([p for t in tests for p in per[t]], pg, pooled)
        out[name] = res
        cells = [f"{res[f]['ade']:.3f} / {res[f]['gd']:.3f} ({res[f]['gd'] / still[f]['gd']:.2f})" for f in fams]
        print(f"{name:<26}" + "".join(f"{c:>26}" for c in cells))
    verbs = sorted({r["motion"] for r in pooled})
    print("\nper verb: GD rad (GD / still)")
    print(f"{'model':<26}" + "".join(f"{v:>16}" for v in verbs))
    flat_still = [p for t in tests for p in preds_by_model["still"][t]]
    for name, per in preds_by_model.items():
        flat = [p for t in tests for p in per[t]]
        cells = []
        for v in verbs:
            gd, ref = _verb_gd(flat, pg, pooled, v), _verb_gd(flat_still, pg, pooled, v)
            cells.append(f"{gd:.3f} ({gd / ref:.2f})" if ref > 1e-6 else f"{gd:.3f}")
        print(f"{name:<26}" + "".join(f"{c:>16}" for c in cells))
    return out


def _scaling(train_records, val, tests, gts, work, args, full_ade: float, base_rows) -> None:
    from egotraj_models.evaluate import table3_row
    from egotraj_models.train import Recipe, train

    fractions = (1.0, 0.5, 0.1, 0.05, 0.01)
    t = "all verbs"
    ades = [full_ade]
    rng = np.random.default_rng(0)
    order = rng.permutation(len(train_records))
    for f in fractions[1:]:
        n = max(8, int(round(f * len(train_records))))
        sub = [train_records[i] for i in order[:n]]
        recipe = Recipe.load("models/recipes/seq2seq.yaml", data="synthetic", output_dir=str(work / f"s2s-{f}"),
                             epochs=args.epochs)
        out = train(recipe, train_records=sub, val_records=val)
        greedy, _ = _predict(out, tests[t], 1)
        ades.append(table3_row(greedy, gts[t], tests[t])["ade"])
    print("\ndata scaling, Seq2Seq (all-verbs test ADE, m): " + ", ".join(f"{f:g}: {a:.4f}"
                                                                        for f, a in zip(fractions, ades)))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ns = [max(8, int(round(f * len(train_records)))) for f in fractions]
    ax.plot(ns, ades, "o-", label="Seq2Seq")
    ax.axhline(base_rows["still"][t]["ade"], ls="--", c="grey", label="object stays still")
    ax.axhline(base_rows["mean training trajectory"][t]["ade"], ls=":", c="k", label="mean training trajectory")
    ax.set_xscale("log")
    ax.set_xlabel("training trajectories")
    ax.set_ylabel("test ADE (m)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.plot, dpi=120)
    print(f"wrote {args.plot}")


def main() -> None:
    from egotraj_models.baselines import MeanTrajectoryBaseline, StillBaseline
    from egotraj_models.cli import ground_truth
    from egotraj_models.evaluate import direction_agreement, format_table5, table3_row, table5_row

    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=int, default=1200, help="takes of every verb (+ half as many rotation-verb takes)")
    ap.add_argument("--test", type=int, default=150)
    ap.add_argument("--move-extra", type=int, default=400, help="extra 'move' takes (directions) in training")
    ap.add_argument("--epochs", type=float, default=15, help="Seq2Seq / USST epochs")
    ap.add_argument("--vlm-epochs", type=float, default=4)
    ap.add_argument("--hidden", type=int, default=64, help="the tiny VLMs' width")
    ap.add_argument("--samples", type=int, default=10, help="best-of-N")
    ap.add_argument("--families", default=",".join(ALL))
    ap.add_argument("--plot", type=Path, default=Path("benchmarks/model_scaling.png"))
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--load", action="append", default=[], metavar="FAMILY=DIR",
                    help="evaluate this family's checkpoint (trained by an earlier run on the same data) instead "
                         "of training it")
    args = ap.parse_args()
    loaded = dict(x.split("=", 1) for x in args.load)
    t0 = time.perf_counter()
    train_records, val, tests = _data(args)
    gts = {t: ground_truth(r, 20) for t, r in tests.items()}
    work = Path(tempfile.mkdtemp(prefix="egotraj-mq-"))
    mean = MeanTrajectoryBaseline().fit(ground_truth(train_records, 20))
    preds = {"still": {t: [StillBaseline().predict(g[0, :3], len(g)) for g in gts[t]] for t in tests},
             "mean training trajectory": {t: [mean.predict(g[0, :3], len(g)) for g in gts[t]] for t in tests}}
    samples, outs, times = {}, {}, {}
    failed = {}
    for family in args.families.split(","):
        try:
            if family in loaded:
                outs[family], times[family] = Path(loaded[family]), float("nan")
            else:
                outs[family], times[family] = _train(family, train_records, val, work, args)
            preds[family], samples[family] = {}, {}
            for t in tests:
                preds[family][t], samples[family][t] = _predict(outs[family], tests[t], args.samples)
        except Exception as e:  # one family's failure is reported, the others still run
            failed[family] = f"{type(e).__name__}: {e}"
            print(f"FAILED {family}: {failed[family]}", flush=True)
            for d in (outs, times, preds, samples):
                d.pop(family, None)
            continue
        quick = {t: table3_row(preds[family][t], gts[t], tests[t]) for t in tests}
        print(f"trained {family} in {times[family]:.0f} s: " + "; ".join(
            f"{t} ADE {q['ade']:.4f} GD {q['gd']:.3f}" for t, q in quick.items()), flush=True)
    rows = _table(tests, preds, gts, list(preds))
    fam_rows = _families(tests, preds, gts)
    print("\nTab. 5 (best-of-N ADE, m; all-verbs test; Gaussian draws for Seq2Seq / USST, nucleus p=0.9 for VLMs)")
    print(format_table5({f: table5_row(samples[f]["all verbs"], gts["all verbs"]) for f in samples}))
    moves = [r for r in tests["all verbs"] if r["motion"] in ("move", "push", "pull")][:40]
    print(f"\npaired descriptions ({len(moves)} move/push/pull test takes x 4 phrases): share moved the stated way")
    pairs = {}
    for family in outs:
        pairs[family] = direction_agreement(lambda recs, o=outs[family]: _predict(o, recs, 1)[0], moves)
        print(f"{family:<26}" + "  ".join(f"{k}: {v:.2f}" for k, v in pairs[family].items()))
    best_base = min(rows["still"]["all verbs"]["ade"], rows["mean training trajectory"]["all verbs"]["ade"])
    if "seq2seq" in rows:
        s = rows["seq2seq"]
        print(f"\nSeq2Seq ADE {s['all verbs']['ade']:.4f} vs best text-blind {best_base:.4f}: "
              f"{100 * (1 - s['all verbs']['ade'] / best_base):.0f} % lower (target >= 40 %)")
        print(f"Seq2Seq GD on the rotation set {s['rotation']['gd']:.3f} vs still {rows['still']['rotation']['gd']:.3f}: "
              f"{s['rotation']['gd'] / rows['still']['rotation']['gd']:.2f} x (target <= 0.8)")
        rot = tests["rotation"]
        for verb in ROTATION_VERBS:
            gd = {m: _verb_gd(preds[m]["rotation"], gts["rotation"], rot, verb) for m in ("seq2seq", "still")}
            n = sum(r["motion"] == verb for r in rot)
            print(f"  {verb} ({n} takes): GD {gd['seq2seq']:.3f} vs still {gd['still']:.3f}: "
                  f"{gd['seq2seq'] / gd['still']:.2f} x (target <= 0.8)")
    if args.json:
        args.json.write_text(json.dumps({"table3": rows, "families": fam_rows, "pairs": pairs, "train_s": times},
                                        indent=1, default=float))
    if not args.no_scaling and "seq2seq" in rows:
        _scaling(train_records, val, tests, gts, work, args, rows["seq2seq"]["all verbs"]["ade"], rows)
    print(f"total {time.perf_counter() - t0:.0f} s")
    if failed:
        raise SystemExit(f"families that failed: {failed}")


if __name__ == "__main__":
    main()
