"""Which checkpoints the model backends use, and checking them before any clip is processed.

The model backends take local paths or Hub ids as parameters; where a config names the backend but not its
checkpoint, the environment supplies it (``EGOTRAJ_DETECTOR_MODEL``, ``EGOTRAJ_SAM_MODEL``,
``EGOTRAJ_DEPTH_MODEL``). Nothing here downloads: a Hub id must be in the local cache when
``HF_HUB_OFFLINE=1``, and a local path must hold a ``config.json``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")

#: (stage, backend) -> {parameter: environment variable} filled in when a config leaves the parameter out
ENV_PARAMS = {("segment", "grounded_sam"): {"detector": "EGOTRAJ_DETECTOR_MODEL", "segmenter": "EGOTRAJ_SAM_MODEL"},
              ("depth", "depth_anything"): {"model": "EGOTRAJ_DEPTH_MODEL"}}


def with_env_defaults(overrides: dict) -> dict:
    """``overrides`` with each model backend's missing checkpoint parameters taken from the environment."""
    out = dict(overrides)
    for (stage, backend), params in ENV_PARAMS.items():
        sc = out.get(stage)
        name = sc if isinstance(sc, str) else (sc or {}).get("backend") if isinstance(sc, dict) else None
        if name != backend:
            continue
        given = dict((sc.get("params") or {}) if isinstance(sc, dict) else {})
        for param, env in params.items():
            if given.get(param) is None and os.environ.get(env):
                given[param] = os.environ[env]
        out[stage] = {"backend": backend, "params": given}
    return out


def check_checkpoint(ref: str | None, what: str, how: str) -> str:
    """``ref`` if it names a usable checkpoint, else ``ValueError`` saying what is missing and how to set it.

    Args:
        ref: a local directory (with ``config.json``) or a Hub id (``org/name``).
        what: the parameter, for the message (``"depth_anything model"``).
        how: how to supply it (``"set EGOTRAJ_DEPTH_MODEL or depth.params.model in --backends"``).
    """
    if not ref:
        raise ValueError(f"{what} is not set: {how}")
    p = Path(ref).expanduser()
    if p.is_dir():
        if not (p / "config.json").exists():
            raise ValueError(f"{what} {ref}: a directory without config.json (not a transformers checkpoint)")
        return ref
    if not HUB_ID.match(ref):
        raise ValueError(f"{what} {ref}: no such directory, and not a Hub id (org/name); {how}")
    if os.environ.get("HF_HUB_OFFLINE") == "1":
        from huggingface_hub import try_to_load_from_cache

        if not isinstance(try_to_load_from_cache(ref, "config.json"), str):
            raise ValueError(f"{what} {ref}: not in the local Hugging Face cache and HF_HUB_OFFLINE=1; download it "
                             f"first or pass a local directory ({how})")
    return ref
