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

from egotraj_data.schema import FIELDS, META_MEMBER, member_name, scalar_fields

_ARRAY_FIELDS = [f for f in FIELDS if not f.is_scalar and not f.is_image and f.name != "key"]
_IMAGE_FIELDS = [f for f in FIELDS if f.is_image]
_NPY_DTYPES = {f.name: np.dtype(f.dtype) for f in _ARRAY_FIELDS}


def _py(v: Any) -> Any:
    """Numpy scalars -> Python scalars for JSON."""
    return v.item() if isinstance(v, np.generic) else v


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
    if isinstance(meta, (bytes, bytearray)):
        meta = json.loads(meta)
    for k, v in (meta or {}).items():  # numpy-formatted datasets give 0-d arrays: back to Python scalars
        rec[k] = v.item() if isinstance(v, (np.ndarray, np.generic)) and np.ndim(v) == 0 else v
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
