"""Training and inference glue for the Seq2Seq baseline (records -> tensors, Trainer, generation)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
from egotraj_models.seq2seq import Seq2SeqConfig, Seq2SeqTrajectory, features_to_pose, pose_features
from egotraj_models.text_encoder import text_encoder


def _image(rec: dict, size: int) -> np.ndarray:
    import cv2

    img = cv2.resize(np.ascontiguousarray(rec["image"]), (size, size), interpolation=cv2.INTER_AREA)
    return (img.astype(np.float32) / 255.0).transpose(2, 0, 1)


class Seq2SeqRunner:
    """Holds the model, its config and text encoder; turns records into tensors and trajectories."""

    def __init__(self, model: Seq2SeqTrajectory, encoder):
        self.model, self.cfg, self.encoder = model, model.cfg, encoder

    @classmethod
    def new(cls, records: list[dict], max_steps: int = 20) -> Seq2SeqRunner:
        """A fresh runner whose position bounds come from ``records``."""
        pos = np.concatenate([r["positions"][:max_steps] for r in records])
        lo, hi = pos.min(0) - 0.05, pos.max(0) + 0.05
        enc = text_encoder()
        cfg = Seq2SeqConfig(text_dim=enc.encode(["x"]).shape[1], max_steps=max_steps, pos_low=tuple(lo.tolist()),
                            pos_high=tuple(hi.tolist()))
        return cls(Seq2SeqTrajectory(cfg), enc)

    def items(self, records: list[dict]) -> list[dict]:
        """Training items of ``records``: text embedding, image tensor and pose features."""
        texts = self.encoder.encode([r.get("action_normalized") or r["action_description"] for r in records])
        out = []
        for r, t in zip(records, texts):
            f = pose_features(r["positions"][: self.cfg.max_steps], r["rotvecs"][: self.cfg.max_steps], self.cfg)
            out.append({"text": t, "image": _image(r, self.cfg.image_size), "poses": f})
        return out

    @staticmethod
    def collate(items: list[dict]) -> dict:
        """Pad items into a batch of tensors with a step mask."""
        import torch

        T = max(len(i["poses"]) for i in items)
        poses = np.zeros((len(items), T, 9), np.float32)
        mask = np.zeros((len(items), T), np.float32)
        for k, i in enumerate(items):
            n = len(i["poses"])
            poses[k, :n], mask[k, :n] = i["poses"], 1
            poses[k, n:] = i["poses"][-1]
        return {"text": torch.tensor(np.stack([i["text"] for i in items])),
                "image": torch.tensor(np.stack([i["image"] for i in items])), "poses": torch.tensor(poses),
                "mask": torch.tensor(mask)}

    def predict(self, records: list[dict], *, samples: int = 1, sample: bool = False, seed: int = 0):
        """Per record, a list of ``samples`` (T, 6) predictions [x, y, z, roll, pitch, yaw]."""
        import torch

        from egotraj_data.geometry import pose_6d

        b = self.collate(self.items(records))
        g = torch.Generator().manual_seed(seed)
        self.model.eval()
        outs = []
        for _ in range(samples):
            f = self.model.generate(b["text"], b["image"], b["poses"][:, 0], self.cfg.max_steps,
                                    sample=sample, generator=g).numpy()
            outs.append(f)
        res = []
        for k, r in enumerate(records):
            T = min(len(r["positions"]), self.cfg.max_steps)
            preds = []
            for f in outs:
                preds.append(pose_6d(*features_to_pose(f[k, :T], self.cfg)))
            res.append(preds)
        return res

    def save(self, out: Path) -> None:
        """Write the weights and config to ``out``."""
        import torch

        out.mkdir(parents=True, exist_ok=True)
        torch.save(self.model.state_dict(), out / "seq2seq.pt")
        (out / "seq2seq_config.json").write_text(json.dumps({"config": asdict(self.cfg),
                                                             "text_encoder": self.encoder.name}, indent=1))

    @classmethod
    def load(cls, path: Path) -> Seq2SeqRunner:
        """A runner written by :meth:`save`."""
        import torch
        from egotraj_models.text_encoder import HashedBagOfWords

        meta = json.loads((Path(path) / "seq2seq_config.json").read_text())
        cfg = meta["config"]
        cfg = Seq2SeqConfig(**{**cfg, "pos_low": tuple(cfg["pos_low"]), "pos_high": tuple(cfg["pos_high"])})
        model = Seq2SeqTrajectory(cfg)
        model.load_state_dict(torch.load(Path(path) / "seq2seq.pt", weights_only=True))
        enc = text_encoder() if meta["text_encoder"] != "hashed-bow" else HashedBagOfWords(cfg.text_dim)
        return cls(model, enc)


def train_seq2seq(recipe, train_records, val_records, out: Path) -> Path:
    """Train the baseline on the Trainer; keep the checkpoint with the best validation ADE (greedy)."""
    from egotraj_models.train import _ListDataset, _trainer, keep_best, param_groups

    from egotraj_data import metrics

    runner = Seq2SeqRunner.new(train_records, recipe.max_steps_traj)
    items = runner.items(train_records)

    def val_ade() -> float:
        preds = [p[0] for p in runner.predict(val_records)]
        return metrics.ade(preds, [r["positions"][: recipe.max_steps_traj] for r in val_records])

    best = keep_best(val_ade, lambda: runner.save(out), out, "val_ade")
    groups = param_groups(runner.model, lambda name: False, recipe.lr_llm, recipe.lr_other, recipe.weight_decay)
    _trainer(runner.model, recipe, _ListDataset(items), Seq2SeqRunner.collate, groups, [best]).train()
    best.write()
    return out
