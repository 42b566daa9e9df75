"""Fine-tuning a VLM with trajectory tokens (BLIP-2, LLaVA-style, Qwen2-VL-style) on the Trainer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

LLM_MARKERS = ("language_model", "lm_head")
VISION_MARKERS = ("vision_model", "vision_tower", "visual", "vision_encoder")


def load_vlm(path: str):
    """Model, tokenizer and image processor from a local path or Hub id (the user supplies the weights)."""
    from transformers import AutoImageProcessor, AutoModelForImageTextToText, AutoTokenizer

    return (AutoModelForImageTextToText.from_pretrained(path), AutoTokenizer.from_pretrained(path),
            AutoImageProcessor.from_pretrained(path))


def save_vlm(vlm, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    vlm.model.save_pretrained(out)
    vlm.tokenizer.save_pretrained(out)
    vlm.image_processor.save_pretrained(out)
    vlm.traj.save(out / "trajectory_tokenizer.json")


def load_trained(path: str | Path):
    """A fine-tuned model directory written by :func:`train_vlm` -> a ready :class:`TrajectoryVLM`."""
    from egotraj_models.adapter import TrajectoryVLM
    from egotraj_models.tokenizer import TrajectoryTokenizer

    model, tok, improc = load_vlm(str(path))
    meta = json.loads((Path(path) / "egotraj_vlm.json").read_text())
    return TrajectoryVLM(model, tok, improc, TrajectoryTokenizer.load(Path(path) / "trajectory_tokenizer.json"),
                         max_steps=meta["max_steps"], initial_pose=meta["initial_pose"])


def train_vlm(recipe, train_records, val_records, out: Path) -> Path:
    from egotraj_models.adapter import TrajectoryVLM
    from egotraj_models.tokenizer import TrajectoryTokenizer
    from egotraj_models.train import _ListDataset, _trainer
    from transformers import TrainerCallback

    from egotraj_data import metrics

    model, tok, improc = load_vlm(recipe.model)
    traj = TrajectoryTokenizer(recipe.n_bins, rotation=recipe.rotation)
    traj.fit([traj.to_6d(r["positions"][: recipe.max_steps_traj], r["rotvecs"][: recipe.max_steps_traj])
              for r in train_records])
    vlm = TrajectoryVLM(model, tok, improc, traj, max_steps=recipe.max_steps_traj, initial_pose=recipe.initial_pose)
    if recipe.freeze_vision:
        for name, p in model.named_parameters():
            if any(m in name for m in VISION_MARKERS):
                p.requires_grad_(False)
    if recipe.lora:
        from peft import LoraConfig, get_peft_model

        model = vlm.model = get_peft_model(model, LoraConfig(**recipe.lora))
    llm, other = [], []
    for name, p in model.named_parameters():
        if p.requires_grad:
            (llm if any(m in name for m in LLM_MARKERS) else other).append(p)
    groups = [g for g in ({"params": llm, "lr": recipe.lr_llm, "weight_decay": recipe.weight_decay},
                          {"params": other, "lr": recipe.lr_other, "weight_decay": recipe.weight_decay}) if g["params"]]
    best = {"ade": float("inf")}
    (out / "egotraj_vlm.json").write_text(json.dumps({"max_steps": recipe.max_steps_traj,
                                                      "initial_pose": recipe.initial_pose}))

    class BestADE(TrainerCallback):  # checkpoint selection by validation ADE (greedy decoding)
        def on_epoch_end(self, args, state, control, **kw):
            gens = vlm.generate(val_records)
            preds = [g[0].trajectory if g[0].ok else None for g in gens]
            gts = [r["positions"][: recipe.max_steps_traj] for r in val_records]
            ade = metrics.ade(preds, gts, on_invalid="ignore") if any(p is not None for p in preds) else float("inf")
            if (np.isfinite(ade) and ade < best["ade"]) or not (out / "config.json").exists():
                best.update(ade=float(ade), epoch=state.epoch)
                save_vlm(vlm, out)
            vlm.model.train()

    trainer = _trainer(model, recipe, _ListDataset(train_records), vlm.collate, groups, [BestADE()])
    trainer.train()
    (out / "best.json").write_text(json.dumps({"val_ade": best["ade"], "epoch": best.get("epoch")}))
    return out
