"""Named backends per pipeline stage, and the raw-data readers, in visible tables of lazy ``"module:Class"``.

Contract: a registered target is a class whose ``__init__`` takes typed keyword-only arguments (never a
config object). :meth:`Registry.check_params` checks a config's ``params`` against those annotations
(unknown names, wrong types, values outside a ``Literal``) before anything runs; listing backends imports
nothing heavy. What each stage's backends must provide (the method every stage calls):

======== ============================================================ =====================================
stage    method                                                       returns
======== ============================================================ =====================================
describe ``describe(clip)``                                           ``Description`` (text, optional span)
rigidity ``classify(text, object_name)``                              ``(name or None, rigid or None)``
localize ``localize(clip, description)``                              ``(start_s, end_s)``
segment  ``segment(clip, object_name)``                               ``Segmentation``
depth    ``estimate(clip)``                                           (T, H, W) metres, NaN = none
track    ``track(clip, mask, depth)``                                 ``Tracks``
camera   ``estimate(clip, depth, dynamic, progress)``                 ``CameraMotion``
calibrate ``calibrate(clip, depth, camera, dynamic, mask)``           ``(depth, PlaneCalibration or None)``
motion   ``fit(clip, inputs)``                                        ``MotionFit``
======== ============================================================ =====================================

A new backend is one file (a class with that method) plus one row in its stage's table below.
"""

from __future__ import annotations

import importlib
import inspect
import types
import typing
from collections.abc import Mapping
from typing import Any

from egotraj_data.errors import BackendNotFoundError


def _type_name(tp) -> str:
    if typing.get_origin(tp) is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def check_value(value: Any, tp) -> bool:
    """Whether ``value`` (as YAML gives it) fits annotation ``tp``.

    Supports ``int``, ``float`` (ints accepted), ``bool`` (never for numbers), ``str``, ``Literal[...]``,
    ``list[T]`` / ``tuple[T, ...]`` (YAML lists), ``dict``, ``X | None`` and ``Any``.
    """
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return True
    if origin is typing.Literal:
        return value in args and not (isinstance(value, bool) and not any(isinstance(a, bool) for a in args))
    if origin in (typing.Union, types.UnionType):
        return any(check_value(value, a) for a in args)
    if tp is type(None):
        return value is None
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        item = args[0] if args else Any
        return all(check_value(v, item) for v in value)
    if origin is dict or tp is dict:
        return isinstance(value, dict)
    return isinstance(value, tp) if isinstance(tp, type) else True


def check_kwargs(fn, params: Mapping[str, Any], where: str) -> None:
    """Raise ``TypeError`` naming every unknown or ill-typed keyword in ``params`` (all at once).

    The keywords allowed are ``fn``'s keyword-only parameters; their annotations give the types.
    """
    sig = inspect.signature(fn)
    hints = typing.get_type_hints(fn)
    allowed = {n: p for n, p in sig.parameters.items() if p.kind is p.KEYWORD_ONLY}
    problems = []
    for name, value in params.items():
        if name not in allowed:
            problems.append(f"unknown parameter '{name}'")
        elif name in hints and not check_value(value, hints[name]):
            problems.append(f"parameter '{name}' must be {_type_name(hints[name])}, got {type(value).__name__} "
                            f"{value!r:.40}")
    if problems:
        accepted = ", ".join(f"{n}: {_type_name(hints.get(n, Any))}" for n in allowed) or "no parameters"
        raise TypeError(f"{where}: {'; '.join(problems)} (it accepts {accepted})")


class Registry:
    """A stage's backend table: ``name -> "module:Class"``."""

    def __init__(self, stage: str, table: Mapping[str, str]):
        """Make a table for ``stage`` from ``name -> "module:Class"`` rows."""
        self.stage = stage
        self._table = dict(table)

    def names(self) -> list[str]:
        """The registered backend names, sorted."""
        return sorted(self._table)

    def resolve(self, name: str) -> type:
        """The class registered as ``name`` (imported now); :class:`BackendNotFoundError` listing the names."""
        if name not in self._table:
            raise BackendNotFoundError(
                f"{self.stage} backend {name!r} is not registered! Available: {', '.join(self.names())}")
        mod, _, attr = self._table[name].partition(":")
        return getattr(importlib.import_module(mod), attr)

    def check_params(self, name: str, params: Mapping[str, Any]) -> None:
        """Check ``params`` against backend ``name``'s typed ``__init__`` without instantiating it.

        A backend whose parameter is itself a mapping of keyword arguments names the function they go to
        in ``NESTED_PARAMS = {param: "module:function"}``; those keywords are checked the same way.
        """
        cls = self.resolve(name)
        where = f"{self.stage} backend {name!r}"
        check_kwargs(cls.__init__, params, where)
        for key, target in getattr(cls, "NESTED_PARAMS", {}).items():
            if params.get(key):
                mod, _, attr = target.partition(":")
                check_kwargs(getattr(importlib.import_module(mod), attr), params[key], f"{where}, '{key}'")

    def create(self, name: str, params: Mapping[str, Any] | None = None):
        """An instance of backend ``name`` built from ``params`` (checked first)."""
        params = dict(params or {})
        self.check_params(name, params)
        return self.resolve(name)(**params)


_S = "egotraj_builders.stages"
DESCRIBE = Registry("describe", {
    "given": f"{_S}.describe:GivenDescription",
    "oracle": f"{_S}.describe:OracleDescription",
    "llm": f"{_S}.describe:LLMDescription",
})
LOCALIZE = Registry("localize", {
    "none": f"{_S}.localize:WholeClip",
    "window": f"{_S}.localize:WindowLocalizer",
    "motion": f"{_S}.localize:MotionLocalizer",
    "llm": f"{_S}.localize:LLMLocalizer",
    "oracle": f"{_S}.localize:OracleLocalizer",
    "description": f"{_S}.localize:DescribedSpan",
    "precomputed": f"{_S}.precomputed:PrecomputedSpan",
})
RIGIDITY = Registry("rigidity", {
    "lexicon": f"{_S}.rigidity:LexiconRigidity",
    "llm": f"{_S}.rigidity:LLMObjectRigidity",
})
SEGMENT = Registry("segment", {
    "given": f"{_S}.segment:GivenMask",
    "oracle": f"{_S}.segment:OracleSegmenter",
    "grabcut": f"{_S}.segment:GrabCutSegmenter",
    "grounded_sam": f"{_S}.grounded_sam:GroundedSamSegmenter",
    "precomputed": f"{_S}.precomputed:PrecomputedMask",
})
DEPTH = Registry("depth", {
    "sensor": f"{_S}.depth:SensorDepth",
    "oracle": f"{_S}.depth:OracleDepth",
    "depth_anything": f"{_S}.depth:DepthAnythingDepth",
    "precomputed": f"{_S}.precomputed:PrecomputedDepth",
})
TRACK = Registry("track", {
    "lk": f"{_S}.track:LucasKanadeTracker",
    "external": f"{_S}.track:ExternalTracks",
    "none": f"{_S}.track:NoTracks",
})
CAMERA = Registry("camera", {
    "auto": f"{_S}.camera:AutoCamera",
    "given": f"{_S}.camera:GivenCameraPoses",
    "registration": f"{_S}.camera:RegistrationCamera",
})
CALIBRATE = Registry("calibrate", {
    "plane": f"{_S}.calibrate:SupportPlaneCalibration",
    "none": f"{_S}.calibrate:NoCalibration",
})
MOTION = Registry("motion", {
    "tracks": f"{_S}.motion:TrackedMotion",
    "given": f"{_S}.given_poses:GivenObjectPoses",
})
#: the pipeline's stages, in the order :func:`egotraj_builders.pipeline.extract` runs them
REGISTRIES = {r.stage: r for r in (DESCRIBE, RIGIDITY, LOCALIZE, SEGMENT, DEPTH, TRACK, CAMERA, CALIBRATE, MOTION)}

#: raw-data readers: a class taking ``(root, **params)`` with ``_split_generators()`` and ``load_clip(task)``
READERS = Registry("source", {
    "egoexo4d": "egotraj_builders.readers.egoexo4d:EgoExo4DReader",
    "hot3d": "egotraj_builders.readers.hot3d:Hot3DClipsReader",
})
