"""The Seq2Seq baseline (paper appendix).

The Seq2Seq baseline (paper appendix): a transformer (4 layers, 4 heads, hidden 256) with an MLP head that
predicts the next pose (as a bounded step from the previous one) autoregressively from the initial pose,
conditioned on the action description (a sentence embedding) and image features.

Pose features per step, first-frame camera coordinates, each normalised to [0, 1]: the position ``[x, y, z]``
by the training bounds, then the rotation relative to t=0 as the first two columns of its matrix,
``(v + 1) / 2`` (continuous, no wrap; Zhou et al.'s 6D representation, decoded by Gram-Schmidt). How a step
changes the rotation is ``Seq2SeqConfig.rotation``:

- ``"tangent"`` (default): a rotation increment ``w`` in first-frame camera axes (radians, ``|w| <=
  rot_step``), ``R(t+1) = exp(w) R(t)``, so a step always stays on SO(3) and turns about an axis. Its error
  is ``log(R_true R^T)``, the geodesic residual;
- ``"6d"``: a residual added to the 6D features themselves (stop 21). A mean step between uncertain turns
  cuts the chord between them, and Gram-Schmidt then jumps (a flip predicted as a sudden 120° turn);
- ``"rpy"``: ``[cos r, sin r, cos p, sin p, cos y, sin y]`` of extrinsic x-y-z roll / pitch / yaw with
  residuals (the earliest form, which old checkpoints keep).

The head predicts a Gaussian (mean and log-std) per step component. It is trained with the Gaussian NLL plus
``mse_weight`` x the squared error of the mean (and optionally ``rot_weight`` x the geodesic angle of the
mean). Greedy decoding uses the mean; sampling draws from the Gaussian (best-of-N).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from egotraj_models import so3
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
    rotation: str = "tangent"  # "tangent" (6D inputs, steps exp(w) R), "6d" (6D residuals) or "rpy" (cos/sin residuals)
    text_every_step: bool = True  # the description's projection added to every decoder input, not only memory
    rot_step: float = 0.5  # "tangent": the largest rotation of one step (rad)
    rot_weight: float = 0.0  # weight of the geodesic angle (rad) between the predicted mean's rotation and the truth


def pose_features(positions: np.ndarray, rotvecs: np.ndarray, cfg: Seq2SeqConfig) -> np.ndarray:
    """(T, 9) features in [0, 1] (see the module docstring)."""
    lo, hi = np.asarray(cfg.pos_low), np.asarray(cfg.pos_high)
    p = (np.asarray(positions, float) - lo) / (hi - lo)
    if cfg.rotation in ("6d", "tangent"):
        R = convert_rotation(np.asarray(rotvecs, float), "rotvec", "matrix")
        cs = R[:, :, :2].transpose(0, 2, 1).reshape(len(R), 6)  # column 0, then column 1
    elif cfg.rotation == "rpy":
        rpy = convert_rotation(np.asarray(rotvecs, float), "rotvec", "rpy")
        cs = np.stack([np.cos(rpy), np.sin(rpy)], -1).reshape(len(rpy), 6)
    else:
        raise ValueError(f"Seq2SeqConfig.rotation must be 'tangent', '6d' or 'rpy', got {cfg.rotation!r}")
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
    if cfg.rotation in ("6d", "tangent"):
        return pos, convert_rotation(six_d_to_matrix(f[:, 3:9] * 2 - 1), "matrix", "rotvec")
    cs = f[:, 3:].reshape(-1, 3, 2) * 2 - 1
    rpy = np.arctan2(cs[..., 1], cs[..., 0])
    return pos, convert_rotation(rpy, "rpy", "rotvec")


def _rotation_features(R: torch.Tensor) -> torch.Tensor:
    """(..., 6) rotation features in [0, 1] of (..., 3, 3) rotations (the 6D form, as :func:`pose_features`)."""
    return (so3.matrix_to_six_d(R) + 1) / 2


#: "tangent": the rotation error (rad) times this is comparable to a 6D feature's change (a column's is theta / 2)
ROT_UNIT = 0.5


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
        out = 12 if cfg.rotation == "tangent" else 18  # means and log-stds: 3 + 3 step components, or 9 features
        self.head = nn.Sequential(nn.Linear(H, H), nn.GELU(), nn.Linear(H, out))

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

    def _predict_steps(self, mem, inputs, text):
        """The steps after each of the (B, L, 9) ``inputs`` (causal).

        Returns the mean next features (B, L, 9), the log-stds (B, L, 12 or 9) and, for ``"tangent"``, the mean
        next rotations (B, L, 3, 3): ``exp(w) R`` with ``|w| <= rot_step`` (else None).
        """
        L = inputs.shape[1]
        causal = nn.Transformer.generate_square_subsequent_mask(L, device=inputs.device)
        h = self.decoder(self._inputs(inputs, text), mem, tgt_mask=causal, tgt_is_causal=True)
        raw, log_std = self.head(h).chunk(2, -1)
        log_std = log_std.clamp(-7, 2)
        if self.cfg.rotation != "tangent":
            return self._step(inputs, raw), log_std, None
        pos = self._step(inputs[..., :3], raw[..., :3])
        R = so3.so3_exp(self.cfg.rot_step * torch.tanh(raw[..., 3:])) @ so3.six_d_to_matrix(inputs[..., 3:] * 2 - 1)
        return torch.cat([pos, _rotation_features(R)], -1), log_std, R

    def _loss(self, mean, log_std, R, target, R_target):
        """(B, L) per-step loss: Gaussian NLL, ``mse_weight`` x squared error, ``rot_weight`` x geodesic angle.

        ``"tangent"``: the errors are the position features' and the rotation's, ``log(R_target R^T)`` in
        radians times :data:`ROT_UNIT`; otherwise the 9 features'.
        """
        if R is None:
            err = target - mean
            R = so3.six_d_to_matrix(mean[..., 3:] * 2 - 1) if self.cfg.rot_weight and self.cfg.rotation == "6d" else None
        else:
            err = torch.cat([target[..., :3] - mean[..., :3], ROT_UNIT * so3.so3_log(R_target @ R.transpose(-1, -2))], -1)
        nll = 0.5 * (err / log_std.exp()) ** 2 + log_std
        per_step = nll.mean(-1) + self.cfg.mse_weight * (err**2).mean(-1)  # NLL for sampling, MSE for the mean
        if self.cfg.rot_weight and R is not None:
            per_step = per_step + self.cfg.rot_weight * so3.geodesic(R, R_target)
        return per_step

    def forward(self, text, image, poses, mask=None, rotations=None, **_):
        """Teacher forcing: ``poses`` (B, T, 9) features, ``rotations`` (B, T, 3, 3); predicts steps 1..T-1.

        Returns ``{"loss": ...}`` (the mean per-step loss over the unmasked steps).
        """
        B, T, _ = poses.shape
        R_target = so3.six_d_to_matrix(poses[:, 1:, 3:] * 2 - 1) if rotations is None else rotations[:, 1:]
        mean, log_std, R = self._predict_steps(self._memory(text, image, poses[:, 0]), poses[:, :-1], text)
        per_step = self._loss(mean, log_std, R, poses[:, 1:], R_target)
        m = torch.ones(B, T - 1, device=poses.device) if mask is None else mask[:, 1:].float()
        return {"loss": (per_step * m).sum() / m.sum().clamp(min=1)}

    @torch.no_grad()
    def generate(self, text, image, pose0, steps: int, *, sample: bool = False, generator=None) -> torch.Tensor:
        """(B, steps, 9) features, autoregressively from ``pose0`` (B, 9); the mean, or a Gaussian draw."""
        mem = self._memory(text, image, pose0)
        seq = [pose0]
        for _ in range(steps - 1):
            mean, log_std, R = self._predict_steps(mem, torch.stack(seq, 1), text)
            nxt, std = mean[:, -1], log_std[:, -1].exp()
            if sample:
                noise = torch.randn(std.shape, generator=generator, device=nxt.device) * std
                if R is None:
                    nxt = (nxt + noise).clamp(0, 1)
                else:
                    R_s = so3.so3_exp(noise[:, 3:] / ROT_UNIT) @ R[:, -1]
                    nxt = torch.cat([(nxt[:, :3] + noise[:, :3]).clamp(0, 1), _rotation_features(R_s)], -1)
            seq.append(nxt)
        return torch.stack(seq, 1)

    def config_dict(self) -> dict:
        """The config as a plain dict."""
        return asdict(self.cfg)
