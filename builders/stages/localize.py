"""Stage 1, temporal action localisation: which span of the clip the action covers.

Every backend's ``localize(clip, description)`` returns ``(start_s, end_s)`` on the clip's clock; the
pipeline then keeps the frames in that span. Offline: ``none`` (the whole clip), ``window`` (the annotated
timestamp ± 2 s, the paper's 4-second clip), ``motion`` (where the image moves more than the head explains),
``oracle`` (the synthetic truth), ``description`` (the span the describer returned). ``llm`` follows the
paper's appendix prompt (up to 8 indexed frames).
"""

from __future__ import annotations

import numpy as np


class WholeClip:
    """The whole clip: for clips that already are the action's span."""

    def __init__(self):
        """No parameters."""

    def localize(self, clip, description=None) -> tuple[float, float]:
        """``(first time, last time)``."""
        return float(clip.times[0]), float(clip.times[-1])


class WindowLocalizer:
    """The paper's fixed clip: ``timestamp ± half_width`` seconds (the clip's middle when it has no timestamp)."""

    def __init__(self, *, half_width: float = 2.0):
        """``half_width``: seconds on either side of the timestamp."""
        self.half_width = float(half_width)

    def localize(self, clip, description=None) -> tuple[float, float]:
        """The window around ``clip.timestamp``."""
        ts = clip.timestamp if clip.timestamp is not None else 0.5 * float(clip.times[0] + clip.times[-1])
        return max(0.0, ts - self.half_width), ts + self.half_width


class MotionLocalizer:
    """Active span of the clip: dense flow (DIS) minus its median (the head's share), thresholded.

    The span is where the residual motion energy exceeds ``fraction`` of its peak, padded by ``pad_s``.
    """

    def __init__(self, *, fraction: float = 0.2, pad_s: float = 0.1):
        """``fraction`` of the peak energy that counts as motion; ``pad_s`` seconds added on each side."""
        self.fraction, self.pad_s = float(fraction), float(pad_s)

    def localize(self, clip, description=None) -> tuple[float, float]:
        """The span of residual motion (the whole clip when it has fewer than 3 frames)."""
        import cv2

        t = np.asarray(clip.times)
        if clip.n_frames < 3:
            return float(t[0]), float(t[-1])
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
        grey = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY) for f in clip.rgb]
        energy = [0.0]
        for a, b in zip(grey[:-1], grey[1:]):
            flow = dis.calc(a, b, None)
            resid = np.linalg.norm(flow - np.median(flow.reshape(-1, 2), axis=0), axis=-1)
            energy.append(float(np.quantile(resid, 0.98)))
        e = np.convolve(np.asarray(energy), np.ones(3) / 3, mode="same")
        active = np.flatnonzero(e > self.fraction * e.max()) if e.max() > 0 else np.arange(len(e))
        return max(float(t[0]), float(t[active[0]]) - self.pad_s), min(float(t[-1]), float(t[active[-1]]) + self.pad_s)


class OracleLocalizer:
    """The synthetic world's true span (``clip.truth.span``)."""

    def __init__(self):
        """No parameters."""

    def localize(self, clip, description=None) -> tuple[float, float]:
        """The true span; ``ValueError`` without the synthetic ground truth."""
        if clip.truth is None or clip.truth.span is None:
            raise ValueError("localisation 'oracle' needs the synthetic ground truth (a ground_truth/ sidecar)")
        return tuple(float(v) for v in clip.truth.span)


class DescribedSpan:
    """The span the describe stage returned with the description (HOT3D: the LLM gives both)."""

    def __init__(self):
        """No parameters."""

    def localize(self, clip, description=None) -> tuple[float, float]:
        """``description.span``; ``ValueError`` when the describer gave none."""
        if description is None or description.span is None:
            raise ValueError("localisation 'description' needs a describe backend that returns a span (llm, oracle)")
        return tuple(float(v) for v in description.span)


class LLMLocalizer:
    """Start/end of the action from up to ``max_frames`` frames with their index drawn on them (paper appendix).

    Args:
        model, base_url, cache_dir: the OpenAI-compatible endpoint (defaults from the environment).
        max_frames: frames shown to the model (the paper: 8, 0.5 s apart over a 4 s clip).
    """

    def __init__(self, *, model: str | None = None, base_url: str | None = None, cache_dir: str | None = None,
                 max_frames: int = 8):
        """Connect lazily; the endpoint must be configured (checked here)."""
        from egotraj_builders.llm import ChatClient

        self.client = ChatClient.from_env(model=model, base_url=base_url, cache_dir=cache_dir)
        self.max_frames = int(max_frames)

    def localize(self, clip, description=None) -> tuple[float, float]:
        """Ask the model for start and end frames of ``description`` with ``clip.object_name``."""
        from egotraj_builders.llm import localize_action

        text = description.text if description is not None else clip.action
        return localize_action(self.client, clip.rgb, clip.times, text, clip.object_name, self.max_frames)
