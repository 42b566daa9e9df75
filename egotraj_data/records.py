"""Records <-> WebDataset members, by the schema: the one place that knows how a field is stored.

A *record* is a flat dict keyed by schema field names; a *sample* is a dict keyed by member names
(``__key__``, ``meta.json``, ``positions.npy``, ``image.jpg``, ...) as in a shard. Decoding never
unpickles: ``.npy`` members are read with ``allow_pickle=False`` and unknown members stay bytes.
"""

from __future__ import annotations

import io
import json
from typing import Any

import numpy as np

from egotraj_data.schema import FIELDS, FIELDS_BY_NAME, META_MEMBER, member_name, scalar_fields

_ARRAY_FIELDS = [f for f in FIELDS if not f.is_scalar and not f.is_image and f.name != "key"]
_IMAGE_FIELDS = [f for f in FIELDS if f.is_image]
_NPY_DTYPES = {f.name: np.dtype(f.dtype) for f in _ARRAY_FIELDS}


def _py(v: Any) -> Any:
    """Numpy scalars and 0-d arrays (as ``datasets``' numpy formatter gives scalars) -> Python scalars."""
    return v.item() if isinstance(v, np.generic) or (isinstance(v, np.ndarray) and v.ndim == 0) else v


def to_sample(record: dict[str, Any]) -> dict[str, Any]:
    """A record as shard members. Image fields must already be encoded bytes (JPEG / PNG)."""
    sample: dict[str, Any] = {"__key__": record["key"],
                              META_MEMBER: {f.name: _py(record[f.name]) for f in scalar_fields() if f.name in record}}
    for f in _ARRAY_FIELDS:
        if record.get(f.name) is not None:
            sample[member_name(f)] = np.ascontiguousarray(record[f.name], dtype=_NPY_DTYPES[f.name])
    for f in _IMAGE_FIELDS:
        v = record.get(f.name)
        if v is not None:
            if not isinstance(v, (bytes, bytearray)):
                raise TypeError(f"field '{f.name}' must be encoded bytes to be stored, got {type(v).__name__}")
            sample[member_name(f)] = bytes(v)
    return sample


def npy_bytes(a: np.ndarray) -> bytes:
    """``a`` as ``.npy`` bytes (no pickle)."""
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def encode_member(name: str, value: Any) -> bytes:
    """Bytes of one member as stored in the tar (npy via ``np.save``, json sorted-free, bytes verbatim)."""
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if name.endswith(".npy"):
        return npy_bytes(np.asarray(value))
    if name.endswith(".json"):
        return json.dumps(value).encode()
    if isinstance(value, str):
        return value.encode()
    raise TypeError(f"cannot encode member {name!r} of type {type(value).__name__}")


def decode_image(data: bytes, field: str) -> np.ndarray:
    """JPEG/PNG bytes -> array (RGB uint8 (H, W, 3), depth uint16 (H, W) mm, mask bool (H, W))."""
    try:
        import cv2

        flag = cv2.IMREAD_COLOR if field == "image" else cv2.IMREAD_UNCHANGED
        arr = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
        if arr is None:
            raise ValueError(f"cannot decode {field}")
        if field == "image":
            arr = arr[..., ::-1]
    except ImportError:  # the light install: Pillow
        from PIL import Image

        arr = np.asarray(Image.open(io.BytesIO(data)))
    if field == "mask":
        return arr > 0
    return arr


def from_sample(sample: dict[str, Any], *, decode_images: bool = True) -> dict[str, Any]:
    """Shard members (bytes, or already-decoded values from ``datasets``) -> a record in schema types."""
    rec: dict[str, Any] = {"key": sample.get("__key__")}
    meta = sample.get(META_MEMBER)
    if meta is None:
        from egotraj_data.errors import SchemaError

        where = f"{sample.get('__url__', 'shard')}: sample {rec['key']!r}"
        raise SchemaError([(META_MEMBER, "missing (a stray member without the sample's other members?)")],
                          where=where)
    if isinstance(meta, (bytes, bytearray)):
        meta = json.loads(meta)
    for k, v in (meta or {}).items():
        if v is None and k in FIELDS_BY_NAME and not FIELDS_BY_NAME[k].required:
            continue  # an optional field the sample was written without (datasets fills it with null)
        rec[k] = _py(v)
    for f in _ARRAY_FIELDS:
        v = sample.get(member_name(f))
        if v is None:
            continue
        if isinstance(v, (bytes, bytearray)):
            v = np.load(io.BytesIO(v), allow_pickle=False)
        rec[f.name] = np.asarray(v, dtype=_NPY_DTYPES[f.name])
    for f in _IMAGE_FIELDS:
        v = sample.get(member_name(f))
        if v is None:
            continue
        if isinstance(v, dict) and "bytes" in v:  # datasets' Image(decode=False)
            v = v["bytes"]
        if isinstance(v, (bytes, bytearray)):
            rec[f.name] = decode_image(v, f.name) if decode_images else bytes(v)
        else:  # a PIL image from datasets
            arr = np.asarray(v)
            rec[f.name] = arr > 0 if f.name == "mask" else arr
    return rec


# ------------------------------------------------------------------ the trajectories config (flat columns)
def _nested_column(values: list, field, typ):
    """A pyarrow column of nested lists (``typ``) from per-row arrays of the field's shape (None = null)."""
    import pyarrow as pa

    dtype = _NPY_DTYPES[field.name]
    arrays = [None if v is None else np.asarray(v, dtype=dtype) for v in values]
    flat = [a.reshape(-1) for a in arrays if a is not None]
    col = pa.array(np.concatenate(flat) if flat else np.zeros(0, dtype), type=pa.from_numpy_dtype(dtype))
    for d in reversed(field.shape[1:]):
        col = pa.FixedSizeListArray.from_arrays(col, d)
    mask = pa.array([a is None for a in arrays]) if any(a is None for a in arrays) else None
    if isinstance(field.shape[0], int):
        col = pa.FixedSizeListArray.from_arrays(col, field.shape[0], mask=mask)
    else:
        offsets = np.concatenate([[0], np.cumsum([0 if a is None else len(a) for a in arrays])]).astype(np.int32)
        col = pa.ListArray.from_arrays(pa.array(offsets), col, mask=mask)
    return col.cast(typ)


def to_columns(records: list[dict[str, Any]], schema=None):
    """Records -> a ``pyarrow.Table`` of the ``trajectories`` config (a column per trajectory field).

    ``schema`` defaults to ``hf_trajectory_features().arrow_schema`` (with the ``datasets`` features in its
    metadata, so any Parquet reader that knows ``datasets`` gets the types back).
    """
    import pyarrow as pa

    from egotraj_data.schema import hf_trajectory_features, trajectory_fields

    schema = schema if schema is not None else hf_trajectory_features().arrow_schema
    cols = []
    for f in trajectory_fields():
        typ = schema.field(f.name).type
        vals = [r.get(f.name) for r in records]
        cols.append(pa.array([_py(v) for v in vals], type=typ) if f.is_scalar else _nested_column(vals, f, typ))
    return pa.Table.from_arrays(cols, schema=schema)


def _as_array(v: Any, dtype: np.dtype) -> np.ndarray:
    """Nested lists, or the object arrays of arrays ``datasets``' numpy formatter gives for them -> ndarray."""
    if isinstance(v, np.ndarray) and v.dtype == object:
        return np.stack([_as_array(x, dtype) for x in v]) if len(v) else np.zeros(0, dtype)
    if isinstance(v, list) and v and isinstance(v[0], np.ndarray):
        return np.stack([np.asarray(x, dtype=dtype) for x in v])
    return np.asarray(v, dtype=dtype)


def from_row(row: dict[str, Any]) -> dict[str, Any]:
    """A ``trajectories`` row (Python lists, numpy arrays or Arrow-derived values) -> a record in schema types."""
    from egotraj_data.schema import trajectory_fields

    rec: dict[str, Any] = {}
    for f in trajectory_fields():
        v = row.get(f.name)
        if v is None:
            continue
        if f.is_scalar:
            rec[f.name] = _py(v)
        else:
            a = _as_array(v, _NPY_DTYPES[f.name])
            rec[f.name] = a.reshape(-1, *f.shape[1:]) if a.size == 0 else a
    return rec
