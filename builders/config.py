"""Pipeline configuration: which backend each stage uses, with what parameters, as frozen dataclasses.

Presets: ``egotraj`` (default; keyframe registration, support-plane depth calibration, refined rotations),
``paper`` (the registration parameters the paper states) and ``release`` (what the official code ran). A YAML file
(``--backends FILE``) overrides stages: ``{stage: {backend: NAME, params: {...}}}``; unknown stages
or parameters are rejected at load time.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from egotraj_builders.registry import REGISTRIES


@dataclass(frozen=True)
class StageConfig:
    backend: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PipelineConfig:
    """Backends per stage plus the rotation-refinement and curation parameters (metres, fractions)."""

    segment: StageConfig = StageConfig("oracle")
    depth: StageConfig = StageConfig("sensor")
    track: StageConfig = StageConfig("lk")
    camera: StageConfig = StageConfig("registration", {"preset": "egotraj"})
    rigidity: StageConfig = StageConfig("lexicon")
    motion_init: str = "kabsch"  # per-step fit: "kabsch" (3D tracks), "pnp" or "joint" (2D tracks + weak depth)
    depth_rel_sigma: float = 0.02  # "joint": relative depth error assumed
    depth_calibration: str = "plane"  # "plane": the depth's local scale near the object fitted to the support
    # plane in every frame (stages/support_plane.py; a no-op where no plane holds the object), to metric scale
    # when the camera poses are given (the plane's distance measured photometrically); "none"
    calibration_params: dict = field(default_factory=dict)  # calibrate_to_plane keyword arguments
    refine_max_rmse: float = 1.0  # keep a refinement only if its inlier RMSE (m) is below this
    depth_window: int = 1  # >1: tracked points and refinement targets read a k x k NaN-aware median of depth
    refine: bool = True  # refine each step against the first frame's object cloud (colored ICP)
    refine_voxel: float = 0.003
    refine_lambda: float = 0.968  # colored ICP: weight of geometry vs colour (Open3D's default 0.968)
    refine_max_dist: float = 0.01
    dynamic_dilate_px: int = 12  # object hull dilation when masking it out of registration
    min_seg_score: float = 0.3
    min_track_fraction: float = 0.2  # a step needs this fraction of the tracks, or a refinement with
    min_refine_fitness: float = 0.5  # this fitness (half the first-frame object cloud within refine_max_dist)
    min_points: int = 12
    min_reg_fitness: float = 0.2
    n_cloud_points: int = 8192

    def stages(self) -> dict[str, StageConfig]:
        return {s: getattr(self, s) for s in REGISTRIES if hasattr(self, s)}

    def validate(self) -> PipelineConfig:
        if self.depth_calibration not in ("none", "plane"):
            raise ValueError(f"depth_calibration must be 'none' or 'plane', got {self.depth_calibration!r}")
        for stage, sc in self.stages().items():
            REGISTRIES[stage].check_params(sc.backend, sc.params)
        return self

    def params_hash(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def backend_names(self) -> dict[str, str]:
        return {s: sc.backend for s, sc in self.stages().items()}


PRESETS = {
    "egotraj": PipelineConfig(),
    "paper": PipelineConfig(camera=StageConfig("registration", {"preset": "paper"})),
    "release": PipelineConfig(camera=StageConfig("registration", {"preset": "release"})),
}


def load_config(preset: str = "egotraj", overrides: dict | str | Path | None = None) -> PipelineConfig:
    """A preset, with stage overrides from a dict or a YAML file; validated before returning."""
    if preset not in PRESETS:
        raise KeyError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
    cfg = PRESETS[preset]
    if overrides is None:
        return cfg.validate()
    if not isinstance(overrides, dict):
        import yaml

        path = Path(overrides)
        overrides = yaml.safe_load(path.read_text()) or {}
        where = str(path)
    else:
        where = "overrides"
    changes: dict[str, Any] = {}
    for key, val in overrides.items():
        if key in REGISTRIES and hasattr(cfg, key):
            if not isinstance(val, dict) or "backend" not in val:
                raise ValueError(f"{where}: stage '{key}' needs {{backend: NAME, params: {{...}}}}")
            extra = set(val) - {"backend", "params"}
            if extra:
                raise ValueError(f"{where}: stage '{key}' has unknown key(s) {sorted(extra)}")
            changes[key] = StageConfig(val["backend"], dict(val.get("params") or {}))
        elif key in PipelineConfig.__dataclass_fields__ and key not in REGISTRIES:
            changes[key] = val
        else:
            raise ValueError(f"{where}: unknown key '{key}'; stages: {sorted(REGISTRIES)}, "
                             f"options: {sorted(set(PipelineConfig.__dataclass_fields__) - set(REGISTRIES))}")
    return replace(cfg, **changes).validate()
