"""USST for object 6DoF: an uncertainty-aware state-space transformer (the paper's Tab. 4 baseline).

USST (Bao et al., ICCV 2023, oppo-us-research/USST) forecasts 3D hand positions from past RGB frames and
positions with a state-space transformer and aleatoric (Gaussian) uncertainty on velocities. The paper trains
it on object poses in place of hand positions, conditioned on the object's initial pose and without the
action description. This adaptation predicts the full 6DoF pose so that it fills a Tab. 3 row:

- *observation model*: the first frame (a small CNN's 4 x 4 feature grid, 16 tokens) and the initial pose
  (position, and the 6D rotation form, all zero rotation at t=0) encoded by a transformer encoder;
- *state transition*: one latent state per future step, a causal transformer over the states that
  cross-attends to the observation (state t sees states < t and the observation);
- *emission*: per step a Gaussian over the velocity, ``[dx, dy, dz]`` in metres / ``pos_scale`` and the
  rotation increment ``w`` (``R(t+1) = exp(w) R(t)``, first-frame camera axes) in radians / ``rot_scale``;
  positions and rotations integrate the velocities from the initial pose;
- *loss*: the Gaussian NLL of the velocities plus that of the integrated positions, whose variance is the
  running sum of the step variances (a random walk), plus ``mse_weight`` x the squared error of the means.

Greedy decoding integrates the means; sampling draws each velocity from its Gaussian (best-of-N).
``text=True`` adds the description's embedding to the observation (an ablation; USST has none).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from egotraj_models.so3 import so3_exp, so3_log
from torch import nn


@dataclass
class USSTConfig:
    """Sizes of the USST adaptation; velocity scales in metres and radians per step."""

    text_dim: int = 384
    hidden: int = 128
    layers: int = 2
    heads: int = 4
    max_steps: int = 20
    image_size: int = 64
    pos_scale: float = 0.02
    rot_scale: float = 0.1
    mse_weight: float = 1.0
    text: bool = False


def velocities(positions: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """(B, T-1, 6) velocity targets ``[dp, w]`` of (B, T, 3) positions and (B, T, 3, 3) rotations (unscaled)."""
    dp = positions[:, 1:] - positions[:, :-1]
    w = so3_log(rotations[:, 1:] @ rotations[:, :-1].transpose(-1, -2))
    return torch.cat([dp, w], -1)


class USST(nn.Module):
    """The USST adaptation (see the module docstring): observation encoder, causal state transition, emission."""

    def __init__(self, cfg: USSTConfig):
        """Build the model from ``cfg``."""
        super().__init__()
        self.cfg = cfg
        H = cfg.hidden
        self.image = nn.Sequential(  # the first frame -> a 4 x 4 grid of visual tokens
            nn.Conv2d(3, 32, 5, 2, 2), nn.GELU(), nn.Conv2d(32, 64, 3, 2, 1), nn.GELU(),
            nn.Conv2d(64, H, 3, 2, 1), nn.GELU(), nn.AdaptiveAvgPool2d(4))
        self.grid = nn.Parameter(torch.randn(16, H) * 0.02)
        self.pose_in = nn.Linear(9, H)
        self.text = nn.Linear(cfg.text_dim, H) if cfg.text else None
        enc = nn.TransformerEncoderLayer(H, cfg.heads, 4 * H, dropout=0.1, batch_first=True, norm_first=True)
        self.observe = nn.TransformerEncoder(enc, cfg.layers, enable_nested_tensor=False)
        self.states = nn.Parameter(torch.randn(cfg.max_steps, H) * 0.02)
        dec = nn.TransformerDecoderLayer(H, cfg.heads, 4 * H, dropout=0.1, batch_first=True, norm_first=True)
        self.transition = nn.TransformerDecoder(dec, cfg.layers)
        self.emit = nn.Sequential(nn.Linear(H, H), nn.GELU(), nn.Linear(H, 12))  # velocity mean, log-variance

    def _observation(self, image, pose0, text=None) -> torch.Tensor:
        tokens = [self.image(image).flatten(2).transpose(1, 2) + self.grid, self.pose_in(pose0)[:, None]]
        if self.text is not None:
            tokens.append(self.text(text)[:, None])
        return self.observe(torch.cat(tokens, 1))

    def velocity_gaussians(self, image, pose0, steps: int, text=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Means and log-variances (B, steps, 6) of the scaled velocities of steps 1..steps."""
        obs = self._observation(image, pose0, text)
        q = self.states[:steps].expand(len(obs), -1, -1)
        causal = nn.Transformer.generate_square_subsequent_mask(steps, device=obs.device)
        mean, log_var = self.emit(self.transition(q, obs, tgt_mask=causal, tgt_is_causal=True)).chunk(2, -1)
        return mean, log_var.clamp(-10, 6)

    def _scale(self, like: torch.Tensor) -> torch.Tensor:
        c = self.cfg
        return like.new_tensor([c.pos_scale] * 3 + [c.rot_scale] * 3)

    def forward(self, image, pose0, positions, rotations, mask=None, text=None, **_):
        """Loss of (B, T, 3) positions and (B, T, 3, 3) rotations (t=0 the initial pose), step mask (B, T)."""
        B, T = positions.shape[:2]
        target = velocities(positions, rotations) / self._scale(positions)
        mean, log_var = self.velocity_gaussians(image, pose0, T - 1, text)
        var = log_var.exp()
        nll_v = 0.5 * ((target - mean) ** 2 / var + log_var)
        cum_err = (target[..., :3] - mean[..., :3]).cumsum(1)  # the position's error, integrated
        cum_var = var[..., :3].cumsum(1)
        nll_p = 0.5 * (cum_err**2 / cum_var + cum_var.log())
        per_step = nll_v.mean(-1) + nll_p.mean(-1) + self.cfg.mse_weight * (
            ((target - mean) ** 2).mean(-1) + (cum_err**2).mean(-1))
        m = torch.ones(B, T - 1, device=positions.device) if mask is None else mask[:, 1:].float()
        return {"loss": (per_step * m).sum() / m.sum().clamp(min=1)}

    @torch.no_grad()
    def generate(self, image, pose0, p0, steps: int, *, sample: bool = False, generator=None, text=None):
        """(positions (B, steps, 3), rotations (B, steps, 3, 3)) from the initial position ``p0`` (B, 3)."""
        mean, log_var = self.velocity_gaussians(image, pose0, steps - 1, text)
        v = mean
        if sample:
            v = mean + torch.randn(mean.shape, generator=generator, device=mean.device) * (0.5 * log_var).exp()
        v = v * self._scale(v)
        pos = torch.cat([p0[:, None], p0[:, None] + v[..., :3].cumsum(1)], 1)
        R = [torch.eye(3, device=v.device).expand(len(v), 3, 3)]
        for t in range(steps - 1):
            R.append(so3_exp(v[:, t, 3:]) @ R[-1])
        return pos, torch.stack(R, 1)

    def config_dict(self) -> dict:
        """The config as a plain dict."""
        return asdict(self.cfg)
