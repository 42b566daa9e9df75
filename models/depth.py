"""The paper's depth extension.

The paper's depth extension: the depth map goes through a *copy* of the image encoder, and its
features are concatenated with the image features before the LLM (BLIP-2 and LLaVA-style models).

:func:`add_depth_encoder` gives the model a second vision path (deep copies of the vision tower and
its projector; for BLIP-2 also the Q-Former, query tokens and projection), registered as submodules
so they train and save with the model, and wraps ``get_image_features`` so that ``pixel_values`` with
6 channels (RGB, then the depth map rendered to 3 channels) yield ``2 N`` image tokens.
"""

from __future__ import annotations

import copy

import numpy as np

PARTS = {"llava": ("vision_tower", "multi_modal_projector"),
         "blip2": ("vision_model", "qformer", "language_projection")}


def depth_to_image(depth_mm: np.ndarray, max_m: float = 3.0) -> np.ndarray:
    """uint16 millimetres -> (H, W, 3) uint8 for the image processor: inverse depth, 0 = no measurement."""
    d = np.asarray(depth_mm, np.float32) / 1000.0
    inv = np.where(d > 0, 1.0 / np.maximum(d, 1e-3), 0.0)
    img = np.clip(inv / (1.0 / 0.2), 0, 1)  # 0.2 m -> white, far -> dark
    return np.repeat((img * 255).astype(np.uint8)[..., None], 3, axis=-1)


def add_depth_encoder(model, family: str):
    """Give ``model`` a depth copy of its image encoder; returns the model (modified in place)."""
    import torch

    if family not in PARTS:
        raise ValueError(f"the depth extension is implemented for {sorted(PARTS)}, not {family!r}")
    owner = model.model if family == "llava" else model
    clone = copy.copy(owner)  # shares the LLM; gets its own vision path below
    clone._modules = dict(owner._modules)
    clone._parameters = dict(owner._parameters)
    depth = torch.nn.ModuleDict({p: copy.deepcopy(getattr(owner, p)) for p in PARTS[family]})
    for p in PARTS[family]:
        clone._modules[p] = depth[p]
    if family == "blip2":
        depth.query_tokens = torch.nn.Parameter(owner.query_tokens.detach().clone())
        clone._parameters["query_tokens"] = depth.query_tokens
    model.depth_encoder = depth
    original = owner.get_image_features

    def get_image_features(pixel_values, *args, **kwargs):
        if pixel_values.shape[1] != 6:
            raise ValueError(f"a depth-extended model needs 6-channel pixel_values (RGB + depth), got "
                             f"{tuple(pixel_values.shape)}")
        rgb = original(pixel_values[:, :3], *args, **kwargs)
        dep = type(owner).get_image_features(clone, pixel_values[:, 3:], *args, **kwargs)
        a, b = rgb.pooler_output, dep.pooler_output
        if isinstance(a, (list, tuple)):  # LLaVA: one (N, D) tensor per image
            rgb.pooler_output = type(a)(torch.cat([x, y], dim=0) for x, y in zip(a, b))
        else:  # BLIP-2: (B, N, D)
            rgb.pooler_output = torch.cat([a, b], dim=1)
        return rgb

    owner.get_image_features = get_image_features
    return model
