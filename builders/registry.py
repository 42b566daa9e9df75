"""Named backends per pipeline stage, in visible tables with lazy ``"module:attr"`` targets.

Contract: a registered target is a class whose ``__init__`` takes typed keyword-only arguments (never
a config object); :meth:`Registry.create` turns a config's ``params`` into those arguments, rejecting
unknown ones before anything runs. Listing backends imports nothing heavy.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

from egotraj_data.errors import BackendNotFoundError


class Registry:
    """A stage's backend table: ``name -> "module:Class"``."""

    def __init__(self, stage: str, table: Mapping[str, str]):
        self.stage = stage
        self._table = dict(table)

    def names(self) -> list[str]:
        return sorted(self._table)

    def resolve(self, name: str) -> type:
        if name not in self._table:
            raise BackendNotFoundError(
                f"{self.stage} backend {name!r} is not registered! Available: {', '.join(self.names())}")
        mod, _, attr = self._table[name].partition(":")
        return getattr(importlib.import_module(mod), attr)

    def check_params(self, name: str, params: Mapping[str, Any]) -> None:
        """Raise ``TypeError`` naming unknown parameters of backend ``name`` (without instantiating it)."""
        cls = self.resolve(name)
        sig = inspect.signature(cls.__init__)
        if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
            return
        allowed = {p for p in sig.parameters if p != "self"}
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise TypeError(f"{self.stage} backend {name!r} has no parameter(s) {unknown}; "
                            f"it accepts {sorted(allowed)}")

    def create(self, name: str, params: Mapping[str, Any] | None = None):
        params = dict(params or {})
        self.check_params(name, params)
        return self.resolve(name)(**params)


_B = "egotraj_builders.backends"
LOCALIZE = Registry("localize", {
    "window": f"{_B}.localize:WindowLocalizer",
    "motion": f"{_B}.localize:MotionLocalizer",
    "llm": f"{_B}.localize:LLMLocalizer",
})
RIGIDITY = Registry("rigidity", {
    "lexicon": f"{_B}.localize:LexiconRigidity",
    "llm": f"{_B}.localize:LLMObjectRigidity",
})
SEGMENT = Registry("segment", {
    "oracle": f"{_B}.segment:OracleSegmenter",
    "grabcut": f"{_B}.segment:GrabCutSegmenter",
    "grounded_sam": f"{_B}.grounded_sam:GroundedSamSegmenter",
})
DEPTH = Registry("depth", {
    "sensor": f"{_B}.depth:SensorDepth",
    "oracle": f"{_B}.depth:OracleDepth",
    "depth_anything": f"{_B}.depth:DepthAnythingDepth",
})
TRACK = Registry("track", {
    "lk": f"{_B}.track:LucasKanadeTracker",
    "external": f"{_B}.track:ExternalTracks",
})
CAMERA = Registry("camera", {
    "given": f"{_B}.camera:GivenCameraPoses",
    "registration": f"{_B}.camera:RegistrationCamera",
})
REGISTRIES = {r.stage: r for r in (LOCALIZE, RIGIDITY, SEGMENT, DEPTH, TRACK, CAMERA)}
