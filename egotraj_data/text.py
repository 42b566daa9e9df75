"""Text conventions of action descriptions (Ego-Exo4D style: "C picks up the mug ...")."""

from __future__ import annotations

import re

_SUBJECT_PREFIX = re.compile(r"^\s*(?:#\s*)?C\s+(?:C\s+)?", flags=re.IGNORECASE)


def normalize_description(text: str) -> str:
    """Strip the camera-wearer marker and normalise whitespace and the final period.

    Ego-Exo4D atomic descriptions begin with ``"C "`` for the camera wearer (older Ego4D
    narrations with ``"#C C "``). The normalised form starts with the verb.

    Example:
        >>> normalize_description("C picks up the mug from the table.")
        'picks up the mug from the table'
    """
    if not isinstance(text, str):
        raise TypeError(f"description must be a str, got {type(text).__name__}")
    out = _SUBJECT_PREFIX.sub("", text, count=1)
    out = re.sub(r"\s+", " ", out).strip()
    return out.rstrip(".").strip()
