"""The Seq2Seq baseline (paper appendix).

The Seq2Seq baseline (paper appendix): a transformer (4 layers, 4 heads, hidden 256) with an MLP head
that predicts the next pose (as a bounded residual step from the previous one) autoregressively from the initial pose, conditioned on the action
description (a sentence embedding) and image features.

Pose features per step, first-frame camera coordinates, each normalised to [0, 1]: the position
``[x, y, z]`` by the training bounds, then the rotation relative to t=0 as ``rotation="6d"`` (default):
the first two columns of its matrix, ``(v + 1) / 2`` (continuous, no wrap; Zhou et al.'s representation,
decoded by Gram-Schmidt), or ``"rpy"`` (the earlier form, which old checkpoints keep):
``[cos r, sin r, cos p, sin p, cos y, sin y]`` of extrinsic x-y-z roll/pitch/yaw, ``(v + 1) / 2``. The head predicts a Gaussian (mean and
log-std) per feature, trained with the Gaussian NLL plus a weighted squared error of the mean: greedy
decoding uses the mean, sampling draws from it (best-of-N).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from egotraj_data.geometry import convert_rotation


@dataclass
class Seq2SeqConfig:
    """Sizes of the Seq2Seq baseline and its position bounds (metres)."""
    text_dim: int = 384
    hidden: int = 256
    layers: int = 4
    heads: int = 4
    max_steps: int = 20
    image_size: int = 64
    pos_low: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    pos_high: tuple[float, float, float] = (1.0, 1.0, 2.0)
    mse_weight: float = 10.0  # weight of the squared error of the mean beside the Gaussian NLL
    rotation: str = "6d"  # rotation features: "6d" (two matrix columns) or "rpy" (cos/sin of roll, pitch, yaw)
    text_every_step: bool = True  # the description's projection added to every decoder input, not only memory


def pose_features(positions: np.ndarray, rotvecs: np.ndarray, cfg: Seq2SeqConfig) -> np.ndarray:
    """(T, 9) features in [0, 1] (see the module docstring)."""
    lo, hi = np.asarray(cfg.pos_low), np.asarray(cfg.pos_high)
    p = (np.asarray(positions, float) - lo) / (hi - lo)
    if cfg.rotation == "6d":
        R = convert_rotation(np.asarray(rotvecs, float), "rotvec", "matrix")
        cs = R[:, :, :2].transpose(0, 2, 1).reshape(len(R), 6)  # column 0, then column 1
    elif cfg.rotation == "rpy":
        rpy = convert_rotation(np.asarray(rotvecs, float), "rotvec", "rpy")
        cs = np.stack([np.cos(rpy), np.sin(rpy)], -1).reshape(len(rpy), 6)
    else:
        raise ValueError(f"Seq2SeqConfig.rotation must be '6d' or 'rpy', got {cfg.rotation!r}")
    return np.concatenate([p, (cs + 1) / 2], 1).astype(np.float32)


def six_d_to_matrix(v: np.ndarray) -> np.ndarray:
    """(N, 6) two matrix columns -> (N, 3, 3) rotations by Gram-Schmidt, defined for degenerate inputs too.

    A zero first column becomes x; a second column parallel to the first is replaced by the axis least
    aligned with it (a sampled or clamped prediction can be either).
    """
    a, b = np.asarray(v[:, :3], float), np.asarray(v[:, 3:6], float)
    na = np.linalg.norm(a, axis=1, keepdims=True)
    c0 = np.where(na > 1e-9, a / np.maximum(na, 1e-12), [1.0, 0.0, 0.0])
    b = b - (c0 * b).sum(1, keepdims=True) * c0
    nb = np.linalg.norm(b, axis=1, keepdims=True)
    fallback = np.eye(3)[np.argmin(np.abs(c0), axis=1)]
    fallback = fallback - (c0 * fallback).sum(1, keepdims=True) * c0
    b = np.where(nb > 1e-6, b, fallback)
    c1 = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.stack([c0, c1, np.cross(c0, c1)], axis=2)


def features_to_pose(f: np.ndarray, cfg: Seq2SeqConfig) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pose_features`: (positions (T, 3), rotvecs (T, 3))."""
    lo, hi = np.asarray(cfg.pos_low), np.asarray(cfg.pos_high)
    pos = f[:, :3] * (hi - lo) + lo
    if cfg.rotation == "6d":
        return pos, convert_rotation(six_d_to_matrix(f[:, 3:9] * 2 - 1), "matrix", "rotvec")
    cs = f[:, 3:].reshape(-1, 3, 2) * 2 - 1
    rpy = np.arctan2(cs[..., 1], cs[..., 0])
    return pos, convert_rotation(rpy, "rpy", "rotvec")


class Seq2SeqTrajectory(nn.Module):
    """The Seq2Seq baseline: text and image features condition an autoregressive pose decoder."""
    def __init__(self, cfg: Seq2SeqConfig):
        super().__init__()
        self.cfg = cfg
        H = cfg.hidden
        self.image = nn.Sequential(  # a small CNN, trained from scratch, on the first frame
            nn.Conv2d(3, 32, 5, 2, 2), nn.GELU(), nn.Conv2d(32, 64, 3, 2, 1), nn.GELU(),
            nn.Conv2d(64, 128, 3, 2, 1), nn.GELU(), nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(128, H))
        self.text = nn.Linear(cfg.text_dim, H)
        self.pose_in = nn.Linear(9, H)
        self.step = nn.Embedding(cfg.max_steps, H)
        layer = nn.TransformerDecoderLayer(H, cfg.heads, 4 * H, dropout=0.1, batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, cfg.layers)
        self.head = nn.Sequential(nn.Linear(H, H), nn.GELU(), nn.Linear(H, 18))  # mean and log-std of 9 features

    @staticmethod
    def _step(prev, raw):
        """Residual update: the next pose is the previous one plus a bounded step (easier than absolute poses)."""
        return (prev + 0.1 * torch.tanh(raw)).clamp(0, 1)

    def _inputs(self, poses, text):
        """Decoder inputs of (B, T, 9) poses: pose and step embeddings (+ the description's, every step)."""
        x = self.pose_in(poses) + self.step(torch.arange(poses.shape[1], device=poses.device))
        return x + self.text(text)[:, None] if self.cfg.text_every_step else x

    def _memory(self, text, image, pose0):
        return torch.stack([self.text(text), self.image(image), self.pose_in(pose0)], 1)

    def forward(self, text, image, poses, mask=None, **_):
        """Teacher forcing: ``poses`` (B, T, 9); predicts steps 1..T-1 from 0..T-2. Returns loss (Gaussian NLL)."""
        B, T, _ = poses.shape
        mem = self._memory(text, image, poses[:, 0])
        x = self._inputs(poses[:, :-1], text)
        causal = nn.Transformer.generate_square_subsequent_mask(T - 1, device=poses.device)
        h = self.decoder(x, mem, tgt_mask=causal, tgt_is_causal=True)
        raw, log_std = self.head(h).chunk(2, -1)
        log_std = log_std.clamp(-7, 2)
        err = poses[:, 1:] - self._step(poses[:, :-1], raw)
        nll = 0.5 * (err / log_std.exp()) ** 2 + log_std
        per_step = nll.mean(-1) + self.cfg.mse_weight * (err**2).mean(-1)  # NLL for sampling, MSE for the mean
        m = torch.ones(B, T - 1, device=poses.device) if mask is None else mask[:, 1:].float()
        loss = (per_step * m).sum() / m.sum().clamp(min=1)
        return {"loss": loss}

    @torch.no_grad()
    def generate(self, text, image, pose0, steps: int, *, sample: bool = False, generator=None) -> torch.Tensor:
        """(B, steps, 9) features, autoregressively from ``pose0`` (B, 9); the mean, or a Gaussian draw."""
        mem = self._memory(text, image, pose0)
        seq = [pose0]
        for _ in range(steps - 1):
            x = self._inputs(torch.stack(seq, 1), text)
            causal = nn.Transformer.generate_square_subsequent_mask(len(seq), device=pose0.device)
            h = self.decoder(x, mem, tgt_mask=causal, tgt_is_causal=True)[:, -1]
            raw, log_std = self.head(h).chunk(2, -1)
            nxt = self._step(seq[-1], raw)
            if sample:
                noise = torch.randn(nxt.shape, generator=generator, device=nxt.device)
                nxt = (nxt + noise * log_std.clamp(-7, 2).exp()).clamp(0, 1)
            seq.append(nxt)
        return torch.stack(seq, 1)

    def config_dict(self) -> dict:
        """The config as a plain dict."""
        return asdict(self.cfg)
