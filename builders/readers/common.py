"""What readers yield: picklable clip descriptions (:class:`ClipTask`), and helpers for raw metadata."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class ClipTask:
    """One clip to build: where its frames are and what it describes. Times in seconds (take clock)."""

    source: str
    split: str
    key: str
    take_uid: str
    take_name: str
    scenario: str
    text: str
    timestamp: float
    start_s: float
    end_s: float
    media: str  # MP4 (Ego-Exo4D) or clip tar (HOT3D)
    calibration: str | None = None
    sidecar: str | None = None
    object_name: str | None = None
    meta: dict = field(default_factory=dict, hash=False, compare=False)


def safe_key(*parts) -> str:
    """A schema-valid key from parts: letters, digits, '_' and '-' only (dots would merge samples)."""
    return "_".join(re.sub(r"[^A-Za-z0-9-]+", "-", str(p)).strip("-") for p in parts)


def as_bool(v) -> bool:
    """Ego-Exo4D flags come as bools or as "0"/"1" strings (also "true"/"false")."""
    if isinstance(v, str):
        return v.strip().lower() in ("1", "true", "yes")
    return bool(v)


def read_json(path: Path, what: str = "", *, error: type[Exception] = ValueError):
    """The JSON document at ``path``; a missing or unreadable file raises ``error`` naming it (and ``what``)."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise (FileNotFoundError if error is ValueError else error)(
            f"{path}: missing" + (f" ({what})" if what else "")) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise error(f"{path}: not valid JSON ({type(e).__name__}: {e})") from None
