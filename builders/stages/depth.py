"""Stage 2b, depth per frame: the sensor's, the synthetic oracle (exact or monocular-like), Depth Anything.

Every backend's ``estimate(clip)`` returns (T, H, W) float32 metres, NaN where there is no estimate.
"""

from __future__ import annotations

from typing import Literal

import numpy as np


class SensorDepth:
    """Depth that came with the clip (``depth/``): metres, NaN where there is no measurement."""

    def __init__(self):
        """No parameters."""

    def estimate(self, clip) -> np.ndarray:
        """The clip's depth; ``ValueError`` when it has none."""
        if clip.depth is None:
            raise ValueError(f"{clip.root}: depth backend 'sensor' needs depth/ frames; use depth_anything")
        return clip.depth


class OracleDepth:
    """Synthetic ground-truth depth, optionally with the monocular-like error model at ``noise_level``.

    Reads the synthetic truth's depth (``clip.truth.depth``) when the clip has it, else the clip's own
    (exact, synthetic) ``depth/``. ``noise_level=0.02`` is the benchmark's "noisy" setting; the error of a
    frame depends on ``seed`` and its source frame index only.
    """

    def __init__(self, *, noise_level: float = 0.0, seed: int = 0, family: Literal["tuning", "heldout"] = "tuning"):
        """Keep the parameters.

        ``noise_level``: relative scale error of the monocular-like model (0 = exact); ``seed``: its seed;
        ``family``: its statistics (:data:`~egotraj_builders.synthetic.noise.NOISE_FAMILIES`).
        """
        self.noise_level, self.seed, self.family = float(noise_level), int(seed), family

    def estimate(self, clip) -> np.ndarray:
        """True depth, optionally with monocular-like error."""
        from egotraj_builders.synthetic.noise import MonocularDepthNoise

        truth = clip.truth.depth if clip.truth is not None else None
        depth = truth if truth is not None else clip.depth
        if depth is None:
            raise ValueError("depth backend 'oracle' needs the synthetic ground truth (depth/ or the sidecar)")
        if self.noise_level <= 0:
            return depth
        noise = MonocularDepthNoise(self.noise_level, depth.shape[1:], self.seed, family=self.family)
        out = np.stack([noise.apply(np.nan_to_num(d, nan=0.0), int(i)) for d, i in zip(depth, clip.frames)])
        out[out <= 0] = np.nan
        return out


class DepthAnythingDepth:
    """Monocular metric depth with Depth Anything (``DepthAnythingForDepthEstimation`` in transformers).

    Args:
        model: a local path or Hub id of a *metric* checkpoint, e.g.
            ``depth-anything/Depth-Anything-V2-Metric-Indoor-Small-hf``; nothing is downloaded in tests.
        device: torch device.
        batch_size: frames per forward pass.
    """

    def __init__(self, *, model: str | None = None, device: str = "cpu", batch_size: int = 8):
        """Check the checkpoint (a local transformers directory, or a cached Hub id offline); weights load on use."""
        from egotraj_builders.model_refs import check_checkpoint

        check_checkpoint(model, "depth backend 'depth_anything' model", "set EGOTRAJ_DEPTH_MODEL to a metric "
                         "Depth Anything checkpoint, or depth.params.model in --backends")
        self.model_id, self.device, self.batch_size = model, device, int(batch_size)
        self._model = self._processor = None

    def _load(self):
        """Processor and model, loaded once."""
        if self._model is None:
            from transformers import AutoImageProcessor, AutoModelForDepthEstimation

            self._processor = AutoImageProcessor.from_pretrained(self.model_id)
            self._model = AutoModelForDepthEstimation.from_pretrained(self.model_id).to(self.device).eval()
        return self._model, self._processor

    def estimate(self, clip) -> np.ndarray:
        """Metric depth of every frame, resized to the frames (bilinear)."""
        import torch

        model, proc = self._load()
        H, W = clip.rgb.shape[1:3]
        out = []
        for i in range(0, clip.n_frames, self.batch_size):
            batch = [f for f in clip.rgb[i : i + self.batch_size]]
            inputs = proc(images=batch, return_tensors="pt").to(self.device)
            with torch.no_grad():
                pred = model(**inputs).predicted_depth  # (B, h, w), metres for metric checkpoints
            pred = torch.nn.functional.interpolate(pred[:, None], size=(H, W), mode="bilinear", align_corners=False)
            out.append(pred[:, 0].float().cpu().numpy())
        depth = np.concatenate(out).astype(np.float32)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        return depth
