"""A point-cloud language model (PointLLM-style) for the 3D rows of Tab. 7 and 3D trajectory generation.

PointLLM itself is not in transformers and its weights are not on the Hub in a loadable form, so this
is the same architecture on any Hugging Face causal LM: a Point-BERT-style tokenizer of the object's
first-frame cloud (the sample's ``points``: (N, 6) xyz in metres, first-frame camera coordinates,
OpenCV axes, + rgb in [0, 1]) — farthest-point-sampled group centres, k nearest neighbours per group,
a shared PointNet over each group's centred points, max-pooled — projected to the LM's hidden size
and put in place of ``n_groups`` ``<point_patch>`` placeholder tokens, like LLaVA's image tokens.
:class:`egotraj_models.adapter.TrajectoryVLM` and :class:`egotraj_models.caption.CaptionVLM` drive it
as the family ``"point"``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

POINT_TOKEN = "<point_patch>"


def farthest_point_sample(xyz: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, 3) -> (B, k) indices; deterministic (starts at the point nearest the centroid)."""
    B, N, _ = xyz.shape
    idx = torch.zeros(B, k, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), device=xyz.device)
    far = ((xyz - xyz.mean(1, keepdim=True)) ** 2).sum(-1).argmin(1)
    ar = torch.arange(B, device=xyz.device)
    for i in range(k):
        idx[:, i] = far
        d = ((xyz - xyz[ar, far][:, None]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        far = dist.argmax(1)
    return idx


class PointTokenizer(nn.Module):
    """(B, N, 6) clouds -> (B, n_groups, out_dim) tokens (Point-BERT's grouping + mini-PointNet)."""

    def __init__(self, out_dim: int, n_groups: int = 32, group_size: int = 32, width: int = 128):
        super().__init__()
        self.n_groups, self.group_size = n_groups, group_size
        self.local = nn.Sequential(nn.Linear(6, width), nn.GELU(), nn.Linear(width, width))
        self.centre = nn.Sequential(nn.Linear(3, width), nn.GELU(), nn.Linear(width, width))
        self.proj = nn.Sequential(nn.Linear(width, out_dim), nn.GELU(), nn.Linear(out_dim, out_dim))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 6) points (xyz metres, rgb) -> (B, n_tokens, hidden) point tokens."""
        xyz = points[..., :3]
        xyz = xyz - xyz.mean(1, keepdim=True)  # translation-normalised; the trajectory carries the position
        scale = xyz.norm(dim=-1).amax(1).clamp_min(1e-6)[:, None, None]
        xyz = xyz / scale
        ar = torch.arange(len(xyz), device=xyz.device)[:, None]
        centres = xyz[ar, farthest_point_sample(xyz, self.n_groups)]  # (B, G, 3)
        knn = torch.cdist(centres, xyz).topk(self.group_size, largest=False).indices  # (B, G, k)
        local = torch.cat([xyz[ar[..., None], knn] - centres[:, :, None], points[..., 3:6][ar[..., None], knn]], -1)
        feat = self.local(local).amax(2) + self.centre(centres)
        return self.proj(feat)


class PointCloudLM(nn.Module):
    """A causal LM that reads ``n_groups`` point tokens in place of its ``<point_patch>`` placeholders.

    ``forward(input_ids, attention_mask, labels, points)`` and ``generate(...)`` follow the transformers
    conventions (``generate`` returns the prompt ids followed by the new ones, as the VLMs do).
    ``save_pretrained`` / ``from_pretrained`` keep the LM in its own format and the point tokenizer beside it.
    """

    def __init__(self, lm, point_token_id: int, *, n_groups: int = 32, group_size: int = 32, width: int = 128):
        super().__init__()
        self.lm, self.point_token_id = lm, point_token_id
        self.settings = {"n_groups": n_groups, "group_size": group_size, "width": width}
        self.point_tokenizer = PointTokenizer(lm.config.hidden_size, **self.settings)
        self.n_groups = n_groups

    @property
    def config(self):
        """The language model's config."""
        return self.lm.config

    def resize_token_embeddings(self, *a, **kw):
        """Resize the language model's embeddings."""
        return self.lm.resize_token_embeddings(*a, **kw)

    def get_input_embeddings(self):
        """The language model's input embeddings."""
        return self.lm.get_input_embeddings()

    def _embeds(self, input_ids: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        emb = self.lm.get_input_embeddings()(input_ids)
        tokens = self.point_tokenizer(points.to(emb.dtype))
        where = input_ids == self.point_token_id
        if int(where.sum()) != tokens.shape[0] * tokens.shape[1]:
            raise ValueError(f"{int(where.sum())} {POINT_TOKEN} placeholders for {tokens.shape[0]} x {tokens.shape[1]} "
                             "point tokens")
        return emb.masked_scatter(where[..., None], tokens.reshape(-1, emb.shape[-1]))

    def forward(self, input_ids, attention_mask=None, labels=None, points=None, **kw):
        """The language model's forward on embeddings with the point tokens spliced in."""
        return self.lm(inputs_embeds=self._embeds(input_ids, points), attention_mask=attention_mask, labels=labels,
                       **kw)

    @torch.no_grad()
    def generate(self, input_ids, attention_mask=None, points=None, **kw):
        """Generate after the prompt; returns the prompt ids followed by the new ones."""
        new = self.lm.generate(inputs_embeds=self._embeds(input_ids, points), attention_mask=attention_mask, **kw)
        prompt = input_ids.repeat_interleave(len(new) // len(input_ids), dim=0)  # num_return_sequences per prompt
        return torch.cat([prompt, new], 1)

    def save_pretrained(self, out: str | Path) -> None:
        """Write the language model, the point tokenizer and ``point_lm.json`` to ``out``."""
        out = Path(out)
        self.lm.save_pretrained(out)
        torch.save(self.point_tokenizer.state_dict(), out / "point_tokenizer.pt")
        (out / "point_lm.json").write_text(json.dumps({"point_token_id": self.point_token_id, **self.settings}))

    @classmethod
    def from_pretrained(cls, path: str | Path) -> PointCloudLM:
        """A point LM written by :meth:`save_pretrained`."""
        from transformers import AutoModelForCausalLM

        path = Path(path)
        meta = json.loads((path / "point_lm.json").read_text())
        model = cls(AutoModelForCausalLM.from_pretrained(path), meta.pop("point_token_id"), **meta)
        model.point_tokenizer.load_state_dict(torch.load(path / "point_tokenizer.pt", weights_only=True))
        return model

    @classmethod
    def from_lm(cls, path: str, **settings) -> tuple[PointCloudLM, object]:
        """A fresh point LM over a causal LM checkpoint.

        A fresh point LM over a causal LM checkpoint (``facebook/opt-1.3b``, a local path, ...) and its
        tokenizer with ``<point_patch>`` added.
        """
        from transformers import AutoModelForCausalLM, AutoTokenizer

        tok = AutoTokenizer.from_pretrained(path)
        tok.add_tokens([POINT_TOKEN], special_tokens=True)
        if tok.pad_token is None:
            tok.pad_token = tok.eos_token
        lm = AutoModelForCausalLM.from_pretrained(path)
        lm.resize_token_embeddings(len(tok), mean_resizing=False)
        return cls(lm, tok.convert_tokens_to_ids(POINT_TOKEN), **settings), tok


def cloud_tensor(record: dict, n: int = 1024) -> torch.Tensor:
    """The record's first-frame object cloud as (1, n, 6) float32 (deterministic subsample or repeat)."""
    pts = np.asarray(record["points"], dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 6 or not len(pts):
        raise ValueError(f"sample {record.get('key', '?')}: field 'points' must be (N, 6) with N > 0, got {pts.shape}")
    idx = np.linspace(0, len(pts) - 1, n).round().astype(int)
    return torch.from_numpy(pts[idx])[None]
