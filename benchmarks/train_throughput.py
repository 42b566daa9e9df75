"""CPU training throughput (samples/s): tiny BLIP-2 / LLaVA / Qwen2-VL with trajectory tokens, and the
Seq2Seq baseline (the paper's size: 4 layers, 4 heads, hidden 256), batch 8, 20-step trajectories.

Run: ``python benchmarks/train_throughput.py``.
"""

from __future__ import annotations

import time

import numpy as np
import torch


def records(n: int, T: int = 20):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        pos = np.cumsum(rng.normal(0, 0.02, (T, 3)), 0) + [0, 0, 0.6]
        rv = np.cumsum(rng.normal(0, 0.05, (T, 3)), 0)
        rv[0] = 0
        out.append({"action_normalized": f"object {i} moves", "action_description": f"C moves object {i}.",
                    "positions": pos, "rotvecs": rv, "image": (rng.random((64, 64, 3)) * 255).astype(np.uint8)})
    return out


def steps_per_s(model, batch, steps: int = 10) -> float:
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    model.train()
    for i in range(steps + 2):
        if i == 2:
            t0 = time.perf_counter()
        loss = model(**batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    from egotraj_models import TrajectoryTokenizer
    from egotraj_models.adapter import TrajectoryVLM
    from egotraj_models.seq2seq_train import Seq2SeqRunner
    from egotraj_models.tiny import tiny_text_tokenizer, tiny_vlm

    torch.set_num_threads(2)
    recs = records(8)
    traj = TrajectoryTokenizer(256)
    traj.fit([traj.to_6d(r["positions"], r["rotvecs"]) for r in recs])
    for fam in ("blip2", "llava", "qwen2_vl"):
        tok = tiny_text_tokenizer()
        model, improc = tiny_vlm(fam, tok)
        vlm = TrajectoryVLM(model, tok, improc, traj)
        batch = vlm.collate(recs)
        print(f"tiny {fam:<9} batch 8, {batch['input_ids'].shape[1]} tokens: {8 * steps_per_s(model, batch):7.1f} samples/s")
    runner = Seq2SeqRunner.new(recs)
    batch = Seq2SeqRunner.collate(runner.items(recs))
    print(f"Seq2Seq (4x4x256) batch 8, 20 steps: {8 * steps_per_s(runner.model, batch):7.1f} samples/s")


if __name__ == "__main__":
    main()
