"""Captioning with and without trajectories (the paper's Tab. 7) on the synthetic world.

The synthetic world decides each description's verb by the motion ("pushes", "lifts", "shakes", ... with
synonyms), and the captioner sees only the first frame, before the motion: the image shows the object,
the trajectory shows what is done with it. For each input, the image (a small BLIP-2-architecture
captioner) and the object's point cloud (the PointLLM-style :class:`PointCloudLM`), two identical
models (randomly initialised from a config; a byte-level BPE trained on the training descriptions) are
trained on CPU with the paper's recipe shape (AdamW, two groups, linear warm-up, best validation Sim_v
kept), one with the trajectory's tokens in the prompt and one without, and scored on held-out samples:
Sim_v (GloVe 6B 50-d), METEOR and BLEU-4 (pycocoevalcap on Java when present, else nltk), plus verb
accuracy and the "most frequent training description" prior. Target: with-trajectory wins on Sim_v.

Run: ``python benchmarks/caption_quality.py [--train 1200 --test 150 --epochs 12] [--json tab7.json]``.
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import time
from pathlib import Path


def main() -> None:
    from egotraj_models.caption import evaluate_captioners, reference
    from egotraj_models.caption_metrics import GloVe, caption_scores, format_table7, table7_row, verb_of
    from egotraj_models.synthetic_records import synthetic_records
    from egotraj_models.tiny import tiny_point_lm, tiny_text_tokenizer, tiny_vlm
    from egotraj_models.train import Recipe, train

    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=int, default=1200)
    ap.add_argument("--test", type=int, default=150)
    ap.add_argument("--epochs", type=float, default=20)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--render", type=int, default=128, help="synthetic first-frame size (px)")
    ap.add_argument("--image-size", type=int, default=64, help="the captioner's input image size (px)")
    ap.add_argument("--impl", default="auto", choices=("auto", "coco", "nltk"))
    ap.add_argument("--inputs", default="image,points", help="comma-separated: image, points")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    t0 = time.perf_counter()
    train_recs = synthetic_records(args.train, seed=10, size=args.render, directed=False)  # as recorded
    test_recs = synthetic_records(args.test, seed=20, split="test", size=args.render, directed=False)
    val_recs = train_recs[-48:]
    print(f"{len(train_recs)} train / {len(test_recs)} test samples in {time.perf_counter() - t0:.0f} s; "
          f"test motions: {dict(collections.Counter(r['motion'] for r in test_recs))}")
    work = Path(tempfile.mkdtemp(prefix="egotraj-cap-"))
    corpus = ["Trajectory:", "\nAction description:"] + [" " + reference(r) for r in train_recs]
    tok = tiny_text_tokenizer(corpus, vocab_size=600)
    tok.add_tokens(["<point_patch>"], special_tokens=True)  # one tokenizer for both inputs
    sources = {}
    for visual in args.inputs.split(","):
        if visual == "image":
            model, improc = tiny_vlm("blip2", tok, hidden=args.hidden, layers=2, image_size=args.image_size,
                                     vision_hidden=args.hidden)
            name = "blip2-tiny"
        else:
            model, improc, name = tiny_point_lm(tok, hidden=args.hidden, layers=2), None, "pointlm-tiny"
        sources[name] = work / name
        for obj in (model, tok, improc):
            if obj is not None:
                obj.save_pretrained(sources[name])
        n_params = sum(p.numel() for p in model.parameters())
        print(f"captioner {name}: {type(model).__name__}, {n_params / 1e6:.2f} M parameters, random init (no weights)")

    runs = {}
    for (base, src), with_traj in [(b, w) for b in sources.items() for w in (False, True)]:
        name = base + ("-traj" if with_traj else "")
        recipe = Recipe(model=str(src), data="synthetic", task="caption", with_trajectory=with_traj,
                        output_dir=str(work / name), epochs=args.epochs, batch_size=16, warmup_epochs=1,
                        lr_llm=1e-3, lr_other=1e-3, max_new_tokens=24,
                        freeze_vision=False)  # random init: there is no pretrained vision tower to keep
        t = time.perf_counter()
        runs[name] = train(recipe, train_records=train_recs, val_records=val_recs)
        dt = time.perf_counter() - t
        best = json.loads((runs[name] / "best.json").read_text())
        print(f"trained {name} in {dt:.0f} s ({len(train_recs) * args.epochs / dt:.0f} samples/s incl. validation), "
              f"best val Sim_v {best['val_sim_v']:.3f} at epoch {best['epoch']:.0f}")

    glove = GloVe()
    res = evaluate_captioners([str(p) for p in runs.values()], test_recs, impl=args.impl, glove=glove)
    refs = [reference(r) for r in test_recs]
    prior = collections.Counter(reference(r) for r in train_recs).most_common(1)[0][0]
    prior_scores = caption_scores([prior] * len(refs), refs, impl=args.impl, glove=glove)
    rows = [table7_row("most frequent description", False, prior_scores), *res["rows"]]
    print(f"\nTab. 7 (synthetic test, {len(refs)} samples; x100)")
    print(format_table7(rows))
    ref_verbs = [verb_of(x) for x in refs]
    for name, preds in res["predictions"].items():
        acc = sum(verb_of(p["generated"]) == v for p, v in zip(preds, ref_verbs)) / len(refs)
        print(f"verb accuracy {name}: {100 * acc:.1f} %")
        for p in preds[:4]:
            print(f"    {p['reference']!r:60} -> {p['generated']!r}")
    by = {r["model"]: r for r in res["rows"]}
    for base in sources:
        w, wo = by[base + "-traj"]["sim_v"], by[base]["sim_v"]
        print(f"{base}: Sim_v with trajectory {100 * w:.2f} vs without {100 * wo:.2f}: {100 * (w - wo):+.2f} "
              f"({'met' if w > wo else 'MISSED'}: target with > without)")
    print(f"total {time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows}, indent=1))


if __name__ == "__main__":
    main()
