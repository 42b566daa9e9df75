"""The EgoTraj sample schema: one declarative table of fields, and everything derived from it.

From :data:`FIELDS` (and nothing else) come the Hugging Face ``datasets.Features`` of both configs
(:func:`hf_features`, :func:`hf_trajectory_features`), the card's YAML ``dataset_info.features``
(:func:`card_features_yaml`), the record validator (:func:`validate`), the WebDataset member names
(:func:`member_name`) and the table printed by ``egotraj schema`` (:func:`table`).

Storage, ``default`` config (WebDataset): each array field is one ``<name>.npy`` member, each image one
``.jpg`` / ``.png`` member, and every scalar field lives in the single ``meta.json`` member (one JSON
object), so a sample is a handful of tar members; the sample key is the WebDataset ``__key__``.
``trajectories`` config (Parquet): one column per field of :func:`trajectory_fields`, named as the field.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from egotraj_data.conventions import Frame
from egotraj_data.errors import SchemaError

SCHEMA_VERSION = "1.2"  # 1.1: optional quality and symmetry_axis; 1.2: optional turn_sd_deg and turn_sd_axis
META_MEMBER = "meta.json"
KEY_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
SOURCES = ("egoexo4d", "hot3d", "synthetic")
SPLITS = ("train", "validation", "test")
#: the Parquet config: one flat, typed column per non-image field (:func:`trajectory_fields`)
TRAJECTORY_CONFIG = "trajectories"

# dtype -> how it is stored. Scalars go to meta.json; the others are members of their own.
_ENCODINGS = {"jpeg": "jpg", "png16": "png", "png8": "png"}
_SCALAR_DTYPES = ("string", "bool", "int32", "int64", "float32", "float64")
_NUMERIC = ("int32", "int64", "float32", "float64", "uint8", "uint16")


@dataclass(frozen=True)
class Field:
    """One field of a sample.

    Args:
        name: field name (the record key; also the member stem for array and image fields).
        dtype: ``string|bool|int32|int64|float32|float64`` for scalars and arrays,
            ``jpeg`` (RGB image), ``png16`` (uint16 depth, millimetres) or ``png8`` (mask).
        shape: array shape; ints are fixed, strings are symbolic dimensions that must agree across
            fields of one record (``"T"`` steps, ``"N"`` points); ``()`` is a scalar.
        unit: physical unit, ``""`` if none.
        frame: coordinate frame (see :class:`~egotraj_data.conventions.Frame`).
        description: one line for the card and ``egotraj schema``.
        required: whether every record must carry it.
        group: section of the table (identity, language, camera, observation, trajectory, quality).
        choices: allowed values for a string field, if closed.
        nan_missing: a float field whose NaN entries mark values not measured (other fields must be finite).
    """

    name: str
    dtype: str
    shape: tuple[int | str, ...] = ()
    unit: str = ""
    frame: Frame = Frame.NONE
    description: str = ""
    required: bool = True
    group: str = "identity"
    choices: tuple[str, ...] | None = None
    nan_missing: bool = False

    @property
    def is_scalar(self) -> bool:
        """Whether the field is a scalar stored in ``meta.json``."""
        return self.shape == () and self.dtype in _SCALAR_DTYPES

    @property
    def is_image(self) -> bool:
        """Whether the field is an encoded image."""
        return self.dtype in _ENCODINGS


def _f(name, dtype, shape=(), unit="", frame=Frame.NONE, desc="", required=True, group="", choices=None,
       nan_missing=False):
    return Field(name, dtype, tuple(shape), unit, frame, desc, required, group, choices, nan_missing)


_CAM = Frame.FIRST_CAMERA
#: values of the ``quality`` field: what the object's shape leaves unobservable of its rotation
QUALITIES = ("ok", "axis_symmetric", "spherical")
FIELDS: tuple[Field, ...] = (
    # identity
    _f("key", "string", desc="unique, sortable sample id; letters, digits, '_' and '-' only (no dots)",
       group="identity"),
    _f("source", "string", desc="raw dataset the sample comes from", group="identity", choices=SOURCES),
    _f("split", "string", desc="dataset split", group="identity", choices=SPLITS),
    _f("scenario", "string", desc="Ego-Exo4D parent task (Cooking, Bike Repair, Health, Music) or HOT3D",
       group="identity"),
    _f("take_uid", "string", desc="Ego-Exo4D take uid, HOT3D sequence id or synthetic take id", group="identity"),
    _f("start_s", "float64", unit="s", desc="start of the trajectory in the take's clock", group="identity"),
    _f("end_s", "float64", unit="s", desc="end of the trajectory in the take's clock", group="identity"),
    _f("fps", "float32", unit="Hz", desc="trajectory sampling rate (20)", group="identity"),
    # language
    _f("action_description", "string", desc="the description as annotated, e.g. 'C picks up the mug.'",
       group="language"),
    _f("action_normalized", "string", desc="the description without the leading 'C ' and final period",
       group="language"),
    _f("verb", "string", desc="main verb lemma, phrasal particles kept ('pick up')", group="language"),
    _f("object_name", "string", desc="name of the manipulated object", group="language"),
    _f("is_rigid", "bool", desc="whether the manipulated object is rigid", group="language"),
    # camera
    _f("fx", "float32", unit="px", desc="pinhole focal length along x", group="camera"),
    _f("fy", "float32", unit="px", desc="pinhole focal length along y", group="camera"),
    _f("cx", "float32", unit="px", desc="principal point x", group="camera"),
    _f("cy", "float32", unit="px", desc="principal point y", group="camera"),
    _f("width", "int32", unit="px", desc="image width", group="camera"),
    _f("height", "int32", unit="px", desc="image height", group="camera"),
    # observation at the first frame
    _f("image", "jpeg", ("H", "W", 3), frame=Frame.IMAGE, desc="RGB image of the first frame (JPEG)",
       group="observation"),
    _f("depth", "png16", ("H", "W"), unit="mm", frame=Frame.IMAGE,
       desc="depth of the first frame, uint16 millimetres, 0 = no measurement (16-bit PNG)",
       group="observation"),
    _f("mask", "png8", ("H", "W"), frame=Frame.IMAGE, desc="manipulated object mask in the first frame (PNG)",
       group="observation"),
    _f("points", "float32", ("N", 6), unit="m, rgb in [0,1]", frame=_CAM,
       desc="object point cloud at the first frame: xyz + rgb, N fixed by the build config",
       group="observation"),
    # trajectory
    _f("positions", "float32", ("T", 3), unit="m", frame=_CAM,
       desc="object centroid per step in first-frame camera coordinates", group="trajectory"),
    _f("rotvecs", "float32", ("T", 3), unit="rad", frame=Frame.OBJECT_INITIAL,
       desc="rotation vector relative to the initial pose (zero at t=0)", group="trajectory"),
    _f("quaternions", "float32", ("T", 4), frame=Frame.OBJECT_INITIAL,
       desc="same rotation as a unit quaternion, scalar-last (x, y, z, w)", group="trajectory"),
    _f("init_bbox", "float32", (8, 3), unit="m", frame=_CAM,
       desc="corners of the minimal oriented bounding box of the initial object points", group="trajectory"),
    _f("camera_poses", "float32", ("T", 4, 4), unit="m", frame=_CAM,
       desc="camera pose per step, T_first_from_t (identity at t=0)", group="trajectory"),
    _f("frame_indices", "int32", ("T",), desc="index of each step's frame in the source video",
       group="trajectory", required=False),
    # quality and provenance
    _f("reg_fitness", "float32", ("T",), desc="camera registration fitness per step (1 at t=0 or given)",
       group="quality"),
    _f("reg_rmse", "float32", ("T",), unit="m", desc="camera registration inlier RMSE per step",
       group="quality"),
    _f("track_kept", "float32", ("T",), desc="fraction of the initial tracked points kept per step",
       group="quality"),
    _f("seg_score", "float32", desc="segmentation confidence of the object mask", group="quality"),
    _f("quality", "string", desc="'axis_symmetric': the object's shape is a surface of revolution about "
       "symmetry_axis, so the rotation about it is seen only in texture, not in shape; 'spherical': about every "
       "axis; 'ok' otherwise", required=False, group="quality", choices=QUALITIES),
    _f("symmetry_axis", "float32", (3,), frame=_CAM, desc="unit symmetry axis of the object at the first frame "
       "(zeros unless quality is 'axis_symmetric')", required=False, group="quality"),
    _f("turn_sd_deg", "float32", ("T",), unit="deg", desc="per step, the standard deviation of the rotation about "
       "the axis that the pixels and the depth hold least (turn_sd_axis), from their information at the fit; a lower "
       "bound (their errors taken as independent): compare steps and samples; 180 where they hold none of it, NaN "
       "where no such fit ran", required=False, group="quality", nan_missing=True),
    _f("turn_sd_axis", "float32", ("T", 3), frame=_CAM, desc="per step, that least-held axis on the object, where "
       "it was at the first frame (unit; zeros where turn_sd_deg is NaN)", required=False, group="quality"),
    _f("pipeline_version", "string", desc="egotraj version that produced the sample", group="quality"),
    _f("backends", "string", desc="JSON object: stage name -> backend name", group="quality"),
    _f("params_hash", "string", desc="sha256 (first 16 hex) of the extraction parameters", group="quality"),
)
FIELDS_BY_NAME: dict[str, Field] = {f.name: f for f in FIELDS}


def member_name(field: Field | str) -> str:
    """WebDataset member (the part after the key) that stores ``field``."""
    f = FIELDS_BY_NAME[field] if isinstance(field, str) else field
    if f.name == "key":
        return "__key__"
    if f.is_scalar:
        return META_MEMBER
    if f.is_image:
        return f"{f.name}.{_ENCODINGS[f.dtype]}"
    return f"{f.name}.npy"


def member_names() -> list[str]:
    """All member names of a sample, in schema order, without duplicates."""
    return list(dict.fromkeys(member_name(f) for f in FIELDS))


def scalar_fields() -> list[Field]:
    """The fields stored inside ``meta.json``."""
    return [f for f in FIELDS if f.is_scalar and f.name != "key"]


def hf_features():
    """The ``datasets.Features`` of a shard row, as ``load_dataset`` on the dataset directory returns it."""
    import datasets as hf

    feats: dict[str, Any] = {"__key__": hf.Value("string")}
    feats[META_MEMBER] = {f.name: hf.Value(f.dtype) for f in scalar_fields()}
    for f in FIELDS:
        if f.name == "key" or f.is_scalar:
            continue
        col = member_name(f)
        if f.is_image:
            feats[col] = hf.Image()
            continue
        shape = tuple(d if isinstance(d, int) else None for d in f.shape)
        if len(shape) == 1:
            feats[col] = hf.List(hf.Value(f.dtype))
        elif len(shape) == 2:
            feats[col] = hf.Array2D(shape=shape, dtype=f.dtype)
        else:
            feats[col] = hf.Array3D(shape=shape, dtype=f.dtype)
    return hf.Features(feats)


def trajectory_fields() -> list[Field]:
    """The fields of the ``trajectories`` config: all but the first frame's observation (images, cloud)."""
    return [f for f in FIELDS if f.group != "observation"]


def hf_trajectory_features():
    """The ``datasets.Features`` of the ``trajectories`` config: a column per field, arrays as nested lists.

    A ``(T, 3)`` field is ``List(List(Value, length=3))``, a fixed ``(8, 3)`` one
    ``List(List(Value, length=3), length=8)``: Parquet's own types, which the Hub viewer shows.
    """
    import datasets as hf

    feats: dict[str, Any] = {}
    for f in trajectory_fields():
        col = hf.Value(f.dtype)
        for d in reversed(f.shape):
            col = hf.List(col, length=d if isinstance(d, int) else -1)
        feats[f.name] = col
    return hf.Features(feats)


def card_features_yaml(config: str = "default") -> list[dict]:
    """``dataset_info.features`` of a config for the card's YAML (``default`` or ``trajectories``)."""
    return (hf_trajectory_features() if config == TRAJECTORY_CONFIG else hf_features())._to_yaml_list()


def table() -> list[dict[str, Any]]:
    """The field table as plain dicts (what ``egotraj schema`` prints)."""
    return [
        {"name": f.name, "group": f.group, "member": member_name(f),
         "trajectories_column": f.name if f in trajectory_fields() else None, "dtype": f.dtype,
         "shape": list(f.shape), "unit": f.unit, "frame": f.frame.value, "required": f.required,
         "description": f.description, **({"choices": list(f.choices)} if f.choices else {})}
        for f in FIELDS
    ]


def table_markdown() -> str:
    """The field table as Markdown (README, card): each field's column in both configs.

    In the ``default`` (WebDataset) config a field's column is its member (scalars are keys of the
    ``meta.json`` struct column); in ``trajectories`` (Parquet) the column is named as the field.
    """
    rows = ["| field | default config column | trajectories column | dtype | shape | unit | frame | required "
            "| description |", "|---|---|---|---|---|---|---|---|---|"]
    for r in table():
        shape = "(" + ", ".join(str(d) for d in r["shape"]) + ")" if r["shape"] else "scalar"
        member = f"`{META_MEMBER}`[`{r['name']}`]" if r["member"] == META_MEMBER else f"`{r['member']}`"
        traj = f"`{r['trajectories_column']}`" if r["trajectories_column"] else "—"
        rows.append(f"| `{r['name']}` | {member} | {traj} | {r['dtype']} | {shape} | {r['unit']} | "
                    f"{r['frame']} | {'yes' if r['required'] else 'no'} | {r['description']} |")
    return "\n".join(rows)


def table_json() -> str:
    """The schema as JSON."""
    return json.dumps({"schema_version": SCHEMA_VERSION, "fields": table()}, indent=2)


def table_yaml() -> str:
    """The schema as YAML."""
    import yaml

    return yaml.safe_dump({"schema_version": SCHEMA_VERSION, "fields": table()}, sort_keys=False)


# --------------------------------------------------------------------------------------------- validation
_PY_TYPES = {"string": (str,), "bool": (bool, np.bool_), "int32": (int, np.integer),
             "int64": (int, np.integer), "float32": (float, int, np.floating, np.integer),
             "float64": (float, int, np.floating, np.integer)}
_IMAGE_DTYPES = {"jpeg": (np.uint8,), "png16": (np.uint16,), "png8": (np.uint8, np.bool_)}


def _check_scalar(f: Field, v: Any) -> str | None:
    if not isinstance(v, _PY_TYPES[f.dtype]) or (f.dtype != "bool" and isinstance(v, (bool, np.bool_))):
        return f"expected {f.dtype}, got {type(v).__name__} {v!r:.40}"
    if f.dtype.startswith("float") and not np.isfinite(v):
        return f"must be finite, got {v!r}"
    if f.choices and v not in f.choices:
        return f"must be one of {list(f.choices)}, got {v!r}"
    return None


def _check_array(f: Field, v: Any, dims: dict[str, tuple[int, str]]) -> str | None:
    if f.is_image and isinstance(v, (bytes, bytearray)):
        return None if len(v) else "encoded image is empty"
    try:
        a = np.asarray(v)
    except Exception as e:  # ragged lists and the like
        return f"not an array ({type(e).__name__}: {e})"
    if f.is_image:
        if a.dtype.type not in _IMAGE_DTYPES[f.dtype]:
            want = [t.__name__ for t in _IMAGE_DTYPES[f.dtype]]
            return f"expected encoded bytes or an array of {want}, got {a.dtype}"
    elif a.dtype.kind not in "biuf":
        return f"expected a numeric array ({f.dtype}), got dtype {a.dtype}"
    elif f.dtype.startswith("float") and not (usable := np.isfinite(a) | (f.nan_missing & np.isnan(a))).all():
        return f"contains {int(usable.size - usable.sum())} {'infinite' if f.nan_missing else 'non-finite'} value(s)"
    if a.ndim != len(f.shape):
        return f"expected shape {_fmt_shape(f.shape)}, got {a.shape}"
    for want, got in zip(f.shape, a.shape):
        if isinstance(want, int) and want != got:
            return f"expected shape {_fmt_shape(f.shape)}, got {a.shape}"
        if isinstance(want, str):
            if want in dims and dims[want][0] != got:
                return f"dimension {want}={got} disagrees with {want}={dims[want][0]} of field '{dims[want][1]}'"
            dims.setdefault(want, (got, f.name))
    return None


def _fmt_shape(shape: tuple) -> str:
    return "(" + ", ".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


def _check_semantics(rec: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Physical consistency of a trajectory: identity at t=0, unit quaternions, rigid camera poses."""
    out: list[tuple[str, str]] = []
    key = rec.get("key")
    if isinstance(key, str) and not KEY_PATTERN.match(key):
        out.append(("key", f"must match {KEY_PATTERN.pattern} (datasets merges keys with dots), got {key!r}"))
    q = rec.get("quaternions")
    if q is not None and np.asarray(q).ndim == 2 and len(q):
        q = np.asarray(q, dtype=np.float64)
        norm_err = np.abs(np.linalg.norm(q, axis=-1) - 1).max()
        if norm_err > 1e-3:
            out.append(("quaternions", f"not unit norm (max |\u2016q\u2016-1| = {norm_err:.2g})"))
        elif abs(abs(q[0, 3]) - 1) > 1e-3:
            out.append(("quaternions", f"must be identity at t=0 (scalar-last), got {q[0].round(4).tolist()}"))
    r = rec.get("rotvecs")
    if r is not None and np.asarray(r).ndim == 2 and len(r) and np.abs(np.asarray(r)[0]).max() > 1e-3:
        out.append(("rotvecs", f"must be zero at t=0 (relative to the initial pose), got {np.asarray(r)[0].tolist()}"))
    if q is not None and r is not None and np.shape(q)[:1] == np.shape(r)[:1] and len(r) and not out:
        from egotraj_data.geometry import geodesic_angle, quat_to_matrix, rotvec_to_matrix

        gap = geodesic_angle(quat_to_matrix(q), rotvec_to_matrix(np.asarray(r, dtype=np.float64))).max()
        if gap > 2e-3:
            out.append(("quaternions", f"disagrees with rotvecs by up to {np.degrees(gap):.3f} deg"))
    P = rec.get("camera_poses")
    if P is not None and np.asarray(P).ndim == 3 and len(P) and np.asarray(P).shape[1:] == (4, 4):
        from egotraj_data.geometry import se3_problems

        P = np.asarray(P, dtype=np.float64)
        out.extend(("camera_poses", m) for m in se3_problems(P, rot_tol=1e-3))
        if np.abs(P[0] - np.eye(4)).max() > 1e-4:
            out.append(("camera_poses", "must be the identity at t=0 (T_first_from_first)"))
    text = rec.get("action_normalized")
    if isinstance(text, str) and text.startswith("C "):
        out.append(("action_normalized", "must not start with the subject marker 'C '"))
    return out


def validate(record: Mapping[str, Any], *, where: str | None = None, semantic: bool = True) -> None:
    """Check a flat record (field name -> value) against :data:`FIELDS`; raise one error listing all problems.

    Args:
        record: mapping from field names to values. Image fields may be encoded bytes or arrays.
        where: context for the message (a file or shard name).
        semantic: also check the trajectory conventions (identity at t=0, unit quaternions, rigid poses).

    Raises:
        SchemaError: naming every offending field, e.g. ``field 'positions': expected shape (T, 3), got (20, 2)``.
    """
    problems: list[tuple[str, str]] = []
    dims: dict[str, tuple[int, str]] = {}
    for name in record:
        if name not in FIELDS_BY_NAME:
            problems.append((name, "unknown field (not in the schema)"))
    for f in FIELDS:
        if f.name not in record or record[f.name] is None:
            if f.required:
                problems.append((f.name, "missing required field"))
            continue
        msg = _check_scalar(f, record[f.name]) if f.is_scalar else _check_array(f, record[f.name], dims)
        if msg:
            problems.append((f.name, msg))
    if semantic and not problems:
        problems.extend(_check_semantics(record))
    if problems:
        raise SchemaError(problems, where=where)


__all__ = [
    "FIELDS", "FIELDS_BY_NAME", "KEY_PATTERN", "META_MEMBER", "QUALITIES", "SCHEMA_VERSION", "SOURCES", "SPLITS",
    "TRAJECTORY_CONFIG", "Field", "card_features_yaml", "hf_features", "hf_trajectory_features", "member_name",
    "member_names", "scalar_fields", "table", "table_json", "table_markdown", "table_yaml", "trajectory_fields",
    "validate",
]
