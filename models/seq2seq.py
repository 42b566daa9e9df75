"""The Seq2Seq baseline (paper appendix).

The Seq2Seq baseline (paper appendix): a transformer (4 layers, 4 heads, hidden 256) with an MLP head
that predicts the next pose (as a bounded residual step from the previous one) autoregressively from the initial pose, conditioned on the action
description (a sentence embedding) and image features.

Pose features per step: ``[x, y, z, cos r, sin r, cos p, sin p, cos y, sin y]`` each normalised to
[0, 1] (positions by the training bounds, angles by ``(v + 1) / 2``), roll/pitch/yaw extrinsic xyz of
the rotation relative to t=0, first-frame camera coordinates. The head predicts a Gaussian (mean and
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


def pose_features(positions: np.ndarray, rotvecs: np.ndarray, cfg: Seq2SeqConfig) -> np.ndarray:
    """(T, 9) features in [0, 1] (see the module docstring)."""
    lo, hi = np.asarray(cfg.pos_low), np.asarray(cfg.pos_high)
    p = (np.asarray(positions, float) - lo) / (hi - lo)
    rpy = convert_rotation(np.asarray(rotvecs, float), "rotvec", "rpy")
    cs = np.stack([np.cos(rpy), np.sin(rpy)], -1).reshape(len(rpy), 6)
    return np.concatenate([p, (cs + 1) / 2], 1).astype(np.float32)


def features_to_pose(f: np.ndarray, cfg: Seq2SeqConfig) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pose_features`: (positions (T, 3), rotvecs (T, 3))."""
    lo, hi = np.asarray(cfg.pos_low), np.asarray(cfg.pos_high)
    pos = f[:, :3] * (hi - lo) + lo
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

    def _memory(self, text, image, pose0):
        return torch.stack([self.text(text), self.image(image), self.pose_in(pose0)], 1)

    def forward(self, text, image, poses, mask=None, **_):
        """Teacher forcing: ``poses`` (B, T, 9); predicts steps 1..T-1 from 0..T-2. Returns loss (Gaussian NLL)."""
        B, T, _ = poses.shape
        mem = self._memory(text, image, poses[:, 0])
        x = self.pose_in(poses[:, :-1]) + self.step(torch.arange(T - 1, device=poses.device))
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
            x = self.pose_in(torch.stack(seq, 1)) + self.step(torch.arange(len(seq), device=pose0.device))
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
