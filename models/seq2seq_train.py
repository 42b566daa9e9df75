"""Training and inference glue for the trained-from-scratch baselines, Seq2Seq and USST.

Records -> tensors, the Trainer, generation. Both read the same batch (description embedding, first frame,
pose features, positions and rotation matrices, first-frame camera coordinates); each model takes its part.
"""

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


def _usst():
    from egotraj_models import usst

    return usst


FAMILIES = ("seq2seq", "usst")


class Seq2SeqRunner:
    """Holds a baseline model (Seq2Seq or USST), its config and text encoder; records -> tensors -> trajectories."""

    def __init__(self, model, encoder, pose_cfg: Seq2SeqConfig | None = None):
        """``pose_cfg``: the pose-feature bounds (the Seq2Seq model's own config for Seq2Seq)."""
        self.model, self.cfg, self.encoder = model, model.cfg, encoder
        self.family = "usst" if type(model).__name__ == "USST" else "seq2seq"
        self.pose_cfg = pose_cfg or model.cfg

    @classmethod
    def new(cls, records: list[dict], max_steps: int = 20, family: str = "seq2seq", **config) -> Seq2SeqRunner:
        """A fresh runner whose position bounds come from ``records``; ``config``: the model config's fields."""
        if family not in FAMILIES:
            raise ValueError(f"baseline family must be one of {FAMILIES}, got {family!r}")
        pos = np.concatenate([r["positions"][:max_steps] for r in records])
        lo, hi = pos.min(0) - 0.05, pos.max(0) + 0.05
        enc = text_encoder()
        dim = enc.encode(["x"]).shape[1]
        pose_cfg = Seq2SeqConfig(text_dim=dim, max_steps=max_steps, pos_low=tuple(lo.tolist()),
                                 pos_high=tuple(hi.tolist()), **(config if family == "seq2seq" else {}))
        if family == "seq2seq":
            return cls(Seq2SeqTrajectory(pose_cfg), enc)
        u = _usst()
        return cls(u.USST(u.USSTConfig(text_dim=dim, max_steps=max_steps, **config)), enc, pose_cfg)

    def items(self, records: list[dict]) -> list[dict]:
        """Training items of ``records``: text embedding, image tensor, pose features, positions, rotations."""
        from egotraj_data.geometry import rotvec_to_matrix

        texts = self.encoder.encode([r.get("action_normalized") or r["action_description"] for r in records])
        out = []
        T = self.cfg.max_steps
        for r, t in zip(records, texts):
            f = pose_features(r["positions"][:T], r["rotvecs"][:T], self.pose_cfg)
            out.append({"text": t, "image": _image(r, self.cfg.image_size), "poses": f,
                        "positions": np.asarray(r["positions"][:T], np.float32),
                        "rotations": rotvec_to_matrix(np.asarray(r["rotvecs"][:T], float)).astype(np.float32)})
        return out

    @staticmethod
    def collate(items: list[dict]) -> dict:
        """Pad items (with their last pose) into a batch of tensors with a step mask."""
        import torch

        T = max(len(i["poses"]) for i in items)
        mask = np.zeros((len(items), T), np.float32)
        batch = {}
        for key in ("poses", "positions", "rotations"):
            rows = []
            for k, i in enumerate(items):
                v = i[key]
                rows.append(np.concatenate([v, np.repeat(v[-1:], T - len(v), axis=0)]))
                mask[k, : len(v)] = 1
            batch[key] = torch.tensor(np.stack(rows))
        pose0 = torch.cat([batch["positions"][:, 0], torch.tensor([[1.0, 0, 0, 0, 1, 0]]).expand(len(items), 6)], 1)
        return {**batch, "text": torch.tensor(np.stack([i["text"] for i in items])),
                "image": torch.tensor(np.stack([i["image"] for i in items])), "mask": torch.tensor(mask),
                "pose0": pose0}

    def _generate(self, b: dict, sample: bool, generator) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per batch row, (positions (T, 3), rotvecs (T, 3)) of one decoding of the whole ``max_steps``."""
        from egotraj_data.geometry import convert_rotation

        T = self.cfg.max_steps
        if self.family == "usst":
            text = b["text"] if self.cfg.text else None
            pos, R = self.model.generate(b["image"], b["pose0"], b["positions"][:, 0], T, sample=sample,
                                         generator=generator, text=text)
            return [(p, convert_rotation(r.astype(float), "matrix", "rotvec")) for p, r in zip(pos.numpy(), R.numpy())]
        f = self.model.generate(b["text"], b["image"], b["poses"][:, 0], T, sample=sample, generator=generator)
        return [features_to_pose(x, self.cfg) for x in f.numpy()]

    def predict(self, records: list[dict], *, samples: int = 1, sample: bool = False, seed: int = 0):
        """Per record, a list of ``samples`` (T, 6) predictions [x, y, z, roll, pitch, yaw]."""
        import torch

        from egotraj_data.geometry import pose_6d

        b = self.collate(self.items(records))
        g = torch.Generator().manual_seed(seed)
        self.model.eval()
        outs = [self._generate(b, sample, g) for _ in range(samples)]
        res = []
        for k, r in enumerate(records):
            T = min(len(r["positions"]), self.cfg.max_steps)
            res.append([pose_6d(o[k][0][:T], o[k][1][:T]) for o in outs])
        return res

    def save(self, out: Path) -> None:
        """Write the weights and config to ``out``."""
        import torch

        out.mkdir(parents=True, exist_ok=True)
        torch.save(self.model.state_dict(), out / "seq2seq.pt")
        doc = {"family": self.family, "config": asdict(self.cfg), "text_encoder": self.encoder.name}
        if self.family == "usst":
            doc["pose_config"] = asdict(self.pose_cfg)
        (out / "seq2seq_config.json").write_text(json.dumps(doc, indent=1))

    @classmethod
    def load(cls, path: Path) -> Seq2SeqRunner:
        """A runner written by :meth:`save`."""
        import torch
        from egotraj_models.text_encoder import encoder_by_name

        meta = json.loads((Path(path) / "seq2seq_config.json").read_text())

        def pose_config(d: dict) -> Seq2SeqConfig:
            d = {"rotation": "rpy", "text_every_step": False, **d}  # checkpoints from before these defaults
            return Seq2SeqConfig(**{**d, "pos_low": tuple(d["pos_low"]), "pos_high": tuple(d["pos_high"])})

        if meta.get("family", "seq2seq") == "usst":
            u = _usst()
            model, pose_cfg = u.USST(u.USSTConfig(**meta["config"])), pose_config(meta["pose_config"])
        else:
            pose_cfg = pose_config(meta["config"])
            model = Seq2SeqTrajectory(pose_cfg)
        model.load_state_dict(torch.load(Path(path) / "seq2seq.pt", weights_only=True))
        return cls(model, encoder_by_name(meta["text_encoder"], model.cfg.text_dim), pose_cfg)


def train_seq2seq(recipe, train_records, val_records, out: Path) -> Path:
    """Train the baseline ``recipe.model`` (seq2seq or usst) on the Trainer; keep the best on validation.

    The kept epoch has the lowest :func:`~egotraj_models.evaluate.relative_to_still` of its greedy predictions
    (ADE and GD, each relative to "object stays still"; ADE alone would ignore how rotation takes turn).

    ``recipe.extra["config"]``: fields of the model's config (``Seq2SeqConfig`` / ``USSTConfig``).
    """
    from egotraj_models.cli import ground_truth
    from egotraj_models.evaluate import relative_to_still
    from egotraj_models.train import _ListDataset, _trainer, keep_best, param_groups

    runner = Seq2SeqRunner.new(train_records, recipe.max_steps_traj, recipe.model, **recipe.extra.get("config", {}))
    items = runner.items(train_records)

    gts = ground_truth(val_records, recipe.max_steps_traj)

    def val_score() -> float:  # position and rotation alike: rotation takes hardly move the centroid
        return relative_to_still([p[0] for p in runner.predict(val_records)], gts)

    best = keep_best(val_score, lambda: runner.save(out), out, "val_vs_still")
    groups = param_groups(runner.model, lambda name: False, recipe.lr_llm, recipe.lr_other, recipe.weight_decay)
    _trainer(runner.model, recipe, _ListDataset(items), Seq2SeqRunner.collate, groups, [best]).train()
    best.write()
    return out
