"""Temporal action localisation, object name and rigidity: offline backends and the LLM backends.

Offline: ``window`` (the annotated timestamp ± 2 s, the paper's 4-second clip), ``motion`` (the span
where the image moves more than the head alone explains) and ``lexicon`` (rule-based object name and a
non-rigid lexicon). The ``llm`` backends follow the paper's appendix prompts (see ``llm.py``).
"""

from __future__ import annotations

import re

import numpy as np

NON_RIGID = frozenset("""towel cloth rag napkin tissue paper dough bag plastic-bag rope string thread
shirt sock jacket glove tape wire cable sponge bread batter lettuce noodle noodles spinach dough
blanket sheet bandage gauze strap band chain hose""".split())
_ARTICLES = r"(?:the|a|an|his|her|their|some|another)"
_STOP = r"(?:\s+(?:from|on|onto|into|in|to|with|towards|toward|at|off|over|under|away|closer|around|up|down|"
_STOP += r"forward|back|aside|out|of|and|using|by|for|vigorously|half)\b|[.,;]|$)"


def extract_object_name(text: str) -> str | None:
    """The manipulated object in an Ego-Exo4D-style description: the first noun phrase after the verb.

    ``"C picks up the mug from the table."`` -> ``"mug"``; ``"C opens the lid of the pot."`` -> ``"lid"``.
    """
    m = re.search(rf"\b{_ARTICLES}\s+([a-z][a-z\- ]*?){_STOP}", text.lower())
    return m.group(1).strip() if m else None


class LexiconRigidity:
    """Object name by rule, rigidity by a lexicon of deformable things (towel, cloth, dough, ...)."""

    def __init__(self, *, extra_non_rigid: list[str] | None = None):
        self.non_rigid = NON_RIGID | set(extra_non_rigid or [])

    def classify(self, text: str, object_name: str | None = None) -> tuple[str | None, bool | None]:
        name = object_name or extract_object_name(text or "")
        if name is None:
            return None, None
        head = name.split()[-1]
        return name, not (head in self.non_rigid or name in self.non_rigid)


class WindowLocalizer:
    """The paper's fixed clip: ``timestamp ± half_width`` seconds."""

    def __init__(self, *, half_width: float = 2.0):
        self.half_width = float(half_width)

    def localize(self, timestamp: float, frames=None, times=None, text: str = "", object_name: str | None = None):
        return max(0.0, timestamp - self.half_width), timestamp + self.half_width


class MotionLocalizer:
    """Active span of the clip: dense flow (DIS) minus its median (the head's share), thresholded.

    The span is where the residual motion energy exceeds ``fraction`` of its peak, padded by ``pad_s``.
    """

    def __init__(self, *, fraction: float = 0.2, pad_s: float = 0.1):
        self.fraction, self.pad_s = float(fraction), float(pad_s)

    def localize(self, timestamp: float, frames=None, times=None, text: str = "", object_name: str | None = None):
        import cv2

        if frames is None or len(frames) < 3:
            return WindowLocalizer().localize(timestamp)
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
        grey = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY) for f in frames]
        energy = [0.0]
        for a, b in zip(grey[:-1], grey[1:]):
            flow = dis.calc(a, b, None)
            resid = np.linalg.norm(flow - np.median(flow.reshape(-1, 2), axis=0), axis=-1)
            energy.append(float(np.quantile(resid, 0.98)))
        e = np.convolve(np.asarray(energy), np.ones(3) / 3, mode="same")
        active = np.flatnonzero(e > self.fraction * e.max()) if e.max() > 0 else np.arange(len(e))
        t = np.asarray(times)
        return max(float(t[0]), float(t[active[0]]) - self.pad_s), min(float(t[-1]), float(t[active[-1]]) + self.pad_s)


class LLMObjectRigidity:
    """Object name and rigidity from an OpenAI-compatible chat model (few-shot, text only)."""

    def __init__(self, *, model: str | None = None, base_url: str | None = None, cache_dir: str | None = None):
        from egotraj_builders.llm import ChatClient

        self.client = ChatClient.from_env(model=model, base_url=base_url, cache_dir=cache_dir)

    def classify(self, text: str, object_name: str | None = None) -> tuple[str | None, bool | None]:
        from egotraj_builders.llm import object_rigidity

        return object_rigidity(self.client, text, object_name)


class LLMLocalizer:
    """Start/end of the action from up to 8 frames with their index drawn on them (paper appendix)."""

    def __init__(self, *, model: str | None = None, base_url: str | None = None, cache_dir: str | None = None,
                 max_frames: int = 8):
        from egotraj_builders.llm import ChatClient

        self.client = ChatClient.from_env(model=model, base_url=base_url, cache_dir=cache_dir)
        self.max_frames = int(max_frames)

    def localize(self, timestamp: float, frames=None, times=None, text: str = "", object_name: str | None = None):
        from egotraj_builders.llm import localize_action

        if frames is None:
            return WindowLocalizer().localize(timestamp)
        return localize_action(self.client, frames, times, text, object_name, self.max_frames)
