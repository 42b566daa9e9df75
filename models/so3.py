"""Rotations in torch for the trained-from-scratch baselines: exp / log maps, the 6D form, geodesic angle.

The numpy counterparts (for data and metrics) are in :mod:`egotraj_data.geometry`; these are differentiable
and batched over leading dimensions, for losses and autoregressive decoding.
"""

from __future__ import annotations

import torch
from torch import nn


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (radians) -> (..., 3, 3) matrices (Rodrigues, stable near zero)."""
    theta = w.norm(dim=-1, keepdim=True).clamp(min=1e-8)
    k = w / theta
    K = torch.zeros((*w.shape[:-1], 3, 3), dtype=w.dtype, device=w.device)
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - K.transpose(-1, -2)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + s * K + (1 - c) * (K @ K)


def _vee_of_skew_part(R: torch.Tensor) -> torch.Tensor:
    """(..., 3): the vector of ``R - R^T`` (2 sin(theta) times the axis, for a rotation)."""
    return torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors (angles below pi - 1e-3)."""
    cos = ((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1 + 1e-6, 1 - 1e-6)
    theta = torch.acos(cos)
    v = _vee_of_skew_part(R)
    scale = torch.where(theta > 1e-4, theta / (2 * torch.sin(theta)), 0.5 + theta**2 / 12)
    return v * scale[..., None]


def six_d_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """(..., 6) two matrix columns -> (..., 3, 3) rotations by Gram-Schmidt (differentiable)."""
    c0 = nn.functional.normalize(v[..., :3], dim=-1, eps=1e-6)
    b = v[..., 3:6] - (c0 * v[..., 3:6]).sum(-1, keepdim=True) * c0
    c1 = nn.functional.normalize(b, dim=-1, eps=1e-6)
    return torch.stack([c0, c1, torch.linalg.cross(c0, c1)], -1)


def matrix_to_six_d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 6): column 0, then column 1."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], -1)


def geodesic(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """(...) angle in radians between (..., 3, 3) rotations, by atan2 (finite gradients at 0 and pi)."""
    D = R_a.transpose(-1, -2) @ R_b
    cos = (D.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    v = _vee_of_skew_part(D)
    return torch.atan2(((v**2).sum(-1) + 1e-10).sqrt() / 2, cos)
