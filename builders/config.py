"""Pipeline configuration: which backend each stage uses with which parameters, as frozen dataclasses.

Presets: ``egotraj`` (default; the clip's own camera poses where it has them (Aria MPS, HOT3D), keyframe
registration where not, support-plane depth calibration, refined rotations),
``paper`` (the registration parameters the paper states) and ``release`` (what the official code ran). A
YAML file or dict (``--backends FILE``) overrides parts of a preset::

    depth: {backend: depth_anything, params: {model: /models/da-v2-metric-indoor-small}}
    camera: {backend: registration, params: {preset: paper}}
    curate: {min_seg_score: 0.4}
    n_points: 4096

Everything is checked when it is loaded: stage names, backend names, every parameter's name and type
against the backend's signature, the curation thresholds and the top-level options; an error names the
key and what is allowed.
"""

from __future__ import annotations

import hashlib
import json
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from egotraj_builders.registry import REGISTRIES, check_value


@dataclass(frozen=True)
class StageConfig:
    """One stage: a backend name from its registry and the keyword arguments of that backend."""

    backend: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CurationConfig:
    """Curation thresholds (paper appendix): a clip failing any of them is dropped with its reason.

    Attributes:
        min_seg_score: segmentation confidence below which the mask is not trusted.
        min_track_fraction: a step needs this fraction of the first frame's tracked points, or
        min_refine_fitness: a refinement against the first frame's object cloud accepted with this fitness,
        max_plane_share: unless this share of the object's points or more lie within ``plane_contact_m``
            (metres; the refinement's correspondence distance) of the support plane there: the table's own
            points then fit the object's surface in many poses (a spoon lying flat, pushed about). Tuning and
            diagnosis clips at 2 % depth error: objects not lying on the table have at most 12 % of their
            points there in the first frame, spoons lying flat 36-59 %. None: no test.
        min_in_view: ... and unless less than this share of the object's first-frame points lies inside the image
            at the step's pose (:func:`~egotraj_builders.stages.curate.in_view`): an object leaving the image is cut
            off, as a first frame's is (``drop_out_of_frame``), and the surface the refinement holds on to at the
            border is not certainly its own. A held-out sphere handed over out of the image, every track lost, was
            refined at fitness 0.86-1.00 onto other surfaces 0.8-0.9 inside the image, 60-78° off; every step that
            a refinement pinned on the tuning lists had the object wholly in view. None: no test.
        min_points: tracked (or object) points with depth in the first frame.
        min_inner_pixels: first-frame object pixels with depth at least 2 px inside the mask's outline, both
            counted as at 448² (:func:`~egotraj_builders.stages.clouds.inner_pixels_at`: at 224² the outline is
            1 px and each pixel counts 4). A thin or distant object's depth is otherwise read at its edges, which a
            monocular estimate smears towards the background: a held-out raw spoon with 18 such pixels was kept
            with its first-frame position 20 cm off at 2 % depth error. 100 (the object's own scale fit's minimum):
            on the tuning sets only two ladles and a spoon have fewer, and their runs came out 5-69° off or were
            dropped for lost tracks (raw tuning takes at 2 %: GD obs 2.06 / 9.62° -> 1.55 / 5.30°, 16 -> 15 of 24
            kept). Counted in the frame's own pixels (stop 39) it dropped 10 of the 13 clips of ``make demo``'s
            224² build; as at 448², one. None: no test.
        min_reg_fitness: camera registration fitness at every step.
        drop_out_of_frame: drop clips whose first-frame mask touches the image border (the object is
            cut off, so its cloud and centroid are partial).
        max_pose_disagreement_deg: drop a clip where the refinement's pose (the shape) and the pixels' fit of
            it disagree by more than this (degrees), median over the steps where both ran (the motion's
            ``pose_disagreement_deg``; off a symmetric object's axis only, never for a sphere): its rotation is
            then not pinned, as for a thin spoon or knife turned under a noisy depth. 2.8: tuning seeds at 2 %
            depth error, where the kept clips more than 5° off all disagree by 2.83-3.57° and all but one of
            those within 5° by at most 2.71°. The pixels' fit is read unbounded (how far they would move the
            pose, also where that is more than the fit may correct), and a step where they show nothing counts
            as unmeasured, not as agreement. None: no test.
        step_disagreement: ``(degrees, steps)``: ... and a refinement does not pin a step (``min_track_fraction``)
            where the pixels' fit is more than ``degrees`` off its pose, at ``steps`` or more such steps without
            tracks (NaN: not measured): where the tracks are lost (the object turned away, the hand over it), the
            refinement can hold on to a wrong part of a symmetric shape at fitness 0.6-0.85, and the median over
            the whole clip does not see a run of such steps at its end. (10, 2): on the tuning seeds at exact, 1 %
            and 2 % depth error, no kept clip has a second step without tracks more than 9.6° off (raw take 3 at
            exact depth, a container turned over and 0.24° off: 12.6°, 9.6°, 8.9°; a mug flipped and refitted as
            not symmetric: 10.7°, then 3.0°). None: no test.
        lost_disagreement_deg: ... and a clip is dropped where, over its steps without tracks (two or more
            measured), the pixels' fit and the refinement's pose disagree by more than this in the median (degrees):
            there the refinement alone pins the pose, and a clip tracked at most steps hides a contradicted run in
            the median over the whole clip (a raw diagnosis take of a bowl handed over, 13-15° off at 1 % and 2 %:
            3.85-3.91° over its 14-15 steps without tracks, 1.3-2.1° over the clip). 3.5: on the tuning seeds at
            exact, 1 % and 2 % depth error no kept clip is over 3.34° (a bowl turned, 1.34° off at 1 %). None: no test.
        min_pinned_share: drop a clip where the refinement against the first frame was accepted with
            ``min_refine_fitness`` at fewer than this share of its steps: its motion then rests on the 2D tracks
            alone (a raw held-out take of a 114-pixel container, 46° off at exact depth). Every clip kept on the
            tuning and diagnosis sets had it accepted at every step. None: no test (also without a refinement).
    """

    min_seg_score: float = 0.3
    min_track_fraction: float = 0.2
    min_refine_fitness: float = 0.5
    max_plane_share: float | None = 0.5
    min_in_view: float | None = 0.95
    plane_contact_m: float = 0.01
    min_points: int = 12
    min_inner_pixels: int | None = 100
    min_reg_fitness: float = 0.2
    drop_out_of_frame: bool = True
    max_pose_disagreement_deg: float | None = 2.8
    step_disagreement: tuple[float, int] | None = (10.0, 2)
    lost_disagreement_deg: float | None = 3.5
    min_pinned_share: float | None = 0.5


@dataclass(frozen=True)
class PipelineConfig:
    """Backends per stage (in the order they run), curation, and two shared options.

    Attributes:
        dynamic_dilate_px: dilation (pixels) of the tracked object's hull when it is masked out of the
            camera registration and the depth calibration (what moves is not the scene).
        n_points: points in the stored first-frame object cloud (``points``, (N, 6)).
        flying_rel, flying_window: the first-frame object cloud leaves out the flying pixels that estimated
            depth smears along the silhouette, between the object and what is behind it: mask pixels whose
            depth is more than ``flying_rel`` (relative) off the median of the mask's depth in the
            ``flying_window`` x ``flying_window`` pixels around them. ``flying_rel: 0`` keeps every pixel.
        lead_in_s: seconds before the localised span kept as the clip's lead-in (``Clip.lead_in``), where
            the object is at rest: the calibration measures the object's own depth scale there when the
            camera poses are metric. 0 keeps none.
        symmetry_lead_in: the symmetry mark (the record's ``quality``) is tested on frame 0's object depth fused
            with the lead-in's (:func:`~egotraj_builders.stages.clouds.fused_at_rest`; the depth backend also
            runs on the lead-in's frames) where the camera poses are metric; the motion's own test keeps frame
            0's cloud. Per-pixel noise, holes and flying pixels change from frame to frame and hide a surface of
            revolution in one frame's cloud. Diagnosis clips 1320-1339 at 2 %: 10 of the 12 kept symmetric objects
            marked, 12 of 12 with it (and a mug whose handle frame 0 hides, as at exact depth); held out, clips
            1340-1359: 8 of 11 -> 11 of 11 at 2 %, 2 of 7 -> 7 of 7 at 5 % (one other marked). The motion, and
            so every accuracy figure, is the same either way.
        centroid_lead_in: where frame 0's depth has a hole over the object (no depth), the trajectory's
            first-frame centroid takes the depth of those points fused over the lead-in (the same fused depth,
            with metric camera poses), not that of the hole's edge. Only the position changes. Raw tuning takes
            (kept runs, ADE obs): 0.50 -> 0.41 cm at 2 %, 2.27 -> 1.52 cm at 5 % (a bottle with half its depth
            missing: 11.4 -> 3.9 cm); tuning clip list: 0.30 -> 0.30 cm at 2 %, 0.66 -> 0.66 cm at 5 %. Giving it
            the lead-in's depth for frame 0's flying pixels too, or everywhere, did less (raw takes at 2 %: 0.42,
            0.41 cm with larger regressions: 0.20 -> 0.66 cm on a bottle).
    """

    describe: StageConfig = StageConfig("given")
    rigidity: StageConfig = StageConfig("lexicon")
    localize: StageConfig = StageConfig("none")
    segment: StageConfig = StageConfig("given")
    depth: StageConfig = StageConfig("sensor")
    track: StageConfig = StageConfig("lk")
    camera: StageConfig = StageConfig("auto", {"preset": "egotraj"})
    calibrate: StageConfig = StageConfig("plane")
    motion: StageConfig = StageConfig("tracks")
    curate: CurationConfig = CurationConfig()
    dynamic_dilate_px: int = 12
    n_points: int = 8192
    flying_rel: float = 0.1
    flying_window: int = 5
    lead_in_s: float = 0.5
    symmetry_lead_in: bool = True
    centroid_lead_in: bool = True

    def stages(self) -> dict[str, StageConfig]:
        """Stage name -> its config, in run order."""
        return {s: getattr(self, s) for s in REGISTRIES}

    def validate(self, where: str = "config") -> PipelineConfig:
        """Check every stage's backend and parameters (``BackendNotFoundError`` / ``TypeError``); return self."""
        for stage, sc in self.stages().items():
            REGISTRIES[stage].check_params(sc.backend, sc.params)
        if (self.n_points < 1 or self.flying_window < 1 or self.dynamic_dilate_px < 0 or self.flying_rel < 0
                or self.lead_in_s < 0):
            raise ValueError(f"{where}: n_points and flying_window must be >= 1, dynamic_dilate_px >= 0, flying_rel "
                             f">= 0 and lead_in_s >= 0, got {self.n_points}, {self.flying_window}, "
                             f"{self.dynamic_dilate_px}, {self.flying_rel} and {self.lead_in_s}")
        return self

    def params_hash(self) -> str:
        """sha256 (first 16 hex) of everything that decides a clip's result: every stage and option."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def backend_names(self) -> dict[str, str]:
        """Stage -> backend name (what a record's ``backends`` field holds)."""
        return {s: sc.backend for s, sc in self.stages().items()}


PRESETS = {
    "egotraj": PipelineConfig(),
    "paper": PipelineConfig(camera=StageConfig("registration", {"preset": "paper"})),
    "release": PipelineConfig(camera=StageConfig("registration", {"preset": "release"})),
}
_OPTIONS = {f.name: f for f in fields(PipelineConfig) if f.name not in REGISTRIES and f.name != "curate"}


def _stage(where: str, key: str, val) -> StageConfig:
    if isinstance(val, str):  # shorthand: `depth: oracle`
        val = {"backend": val}
    if not isinstance(val, dict) or "backend" not in val:
        raise ValueError(f"{where}: stage '{key}' needs {{backend: NAME, params: {{...}}}}, got {val!r:.60}")
    extra = sorted(set(val) - {"backend", "params"})
    if extra:
        raise ValueError(f"{where}: stage '{key}' has unknown key(s) {extra}; allowed: backend, params")
    params = val.get("params") or {}
    if not isinstance(val["backend"], str) or not isinstance(params, dict):
        raise ValueError(f"{where}: stage '{key}': backend must be a name and params a mapping")
    return StageConfig(val["backend"], dict(params))


def _curation(where: str, val, base: CurationConfig) -> CurationConfig:
    if not isinstance(val, dict):
        raise ValueError(f"{where}: 'curate' must be a mapping of thresholds, got {val!r:.60}")
    known = typing.get_type_hints(CurationConfig)
    for k, v in val.items():
        if k not in known:
            raise ValueError(f"{where}: curate has no key '{k}'; allowed: {', '.join(known)}")
        if not check_value(v, known[k]):
            raise ValueError(f"{where}: curate.{k} must be {known[k].__name__}, got {type(v).__name__} {v!r:.40}")
    return replace(base, **val)


def apply_overrides(cfg: PipelineConfig, overrides: dict, where: str = "overrides") -> PipelineConfig:
    """``cfg`` with stages / curation / options replaced from a mapping; checked whole, then returned."""
    if not isinstance(overrides, dict):
        raise ValueError(f"{where}: must be a mapping of stage names to {{backend, params}}, got "
                         f"{type(overrides).__name__}")
    changes: dict[str, Any] = {}
    for key, val in overrides.items():
        if key in REGISTRIES:
            changes[key] = _stage(where, key, val)
        elif key == "curate":
            changes[key] = _curation(where, val, cfg.curate)
        elif key in _OPTIONS:
            tp = typing.get_type_hints(PipelineConfig)[key]
            if not check_value(val, tp):
                raise ValueError(f"{where}: '{key}' must be {tp.__name__}, got {type(val).__name__} {val!r:.40}")
            changes[key] = val
        else:
            raise ValueError(f"{where}: unknown key '{key}'; stages: {', '.join(REGISTRIES)}; "
                             f"other keys: curate, {', '.join(_OPTIONS)}")
    return replace(cfg, **changes).validate(where)


def read_overrides(path: str | Path) -> dict:
    """A ``--backends`` YAML file as a mapping; a one-line error naming the file on bad YAML."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: backends file not found") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ValueError(f"{path}: not valid YAML{at} ({getattr(e, 'problem', None) or type(e).__name__})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must be a mapping of stage names to {{backend, params}}, got {type(data).__name__}")
    return data


def load_config(preset: str = "egotraj", overrides: dict | str | Path | None = None) -> PipelineConfig:
    """A preset, with overrides from a dict or a YAML file; checked whole before returning."""
    if preset not in PRESETS:
        raise KeyError(f"unknown preset {preset!r}; known: {', '.join(sorted(PRESETS))}")
    if overrides is None:
        return PRESETS[preset].validate(f"preset {preset!r}")
    if isinstance(overrides, dict):
        return apply_overrides(PRESETS[preset], overrides)
    return apply_overrides(PRESETS[preset], read_overrides(overrides), str(overrides))
