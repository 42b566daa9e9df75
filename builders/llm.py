"""An OpenAI-compatible chat client with the paper's appendix prompts.

An OpenAI-compatible chat client for temporal localisation, object names and rigidity, and HOT3D
descriptions, with the paper's appendix prompts.

Configuration from the environment: ``EGOTRAJ_LLM_BASE_URL`` (or ``OPENAI_BASE_URL``, default
``https://api.openai.com/v1``), ``EGOTRAJ_LLM_MODEL`` (default ``gpt-4o``) and ``EGOTRAJ_LLM_API_KEY``
(or ``OPENAI_API_KEY``). The key is sent as a bearer token and never logged, cached or written:
cache keys hash the request body, which does not contain it. Retries with exponential backoff on
429, 5xx and timeouts; replies must be strict JSON objects, else :class:`LLMResponseError`.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np

from egotraj_data.errors import EgoTrajError

OBJECT_PROMPT = """You are given an action description from an egocentric video, written as "C <verb>s ...", where C is the camera wearer.
Name the single object that C manipulates (moves with the hand), as a short noun phrase, and say whether it is rigid.
Answer only with JSON: {"object": "<name>", "rigid": true|false}.
Examples:
"C picks up the knife from the chopping board." -> {"object": "knife", "rigid": true}
"C folds the towel on the table." -> {"object": "towel", "rigid": false}
"C opens the lid of the pot." -> {"object": "lid", "rigid": true}
"C kneads the dough with both hands." -> {"object": "dough", "rigid": false}
"C places the bottle on the shelf." -> {"object": "bottle", "rigid": true}"""

LOCALIZE_PROMPT = """You are given up to 8 frames of an egocentric video, in temporal order, each with its index drawn in the top-left corner, an action description and the manipulated object.
Find the frame where the action starts (the object begins to move) and the frame where it ends (the object stops moving).
Answer only with JSON: {"start": <index>, "end": <index>}, with start <= end."""

HOT3D_PROMPT = """You are given frames of an egocentric video of hands manipulating objects, and the name of the object of interest.
Describe in one sentence what the camera wearer C does with that object, in the style "C <verb>s the <object> ...".
Answer only with JSON: {"description": "<sentence>", "start": <index>, "end": <index>}."""


class LLMError(EgoTrajError, RuntimeError):
    """The chat endpoint failed (after retries), or is not configured."""


class LLMResponseError(LLMError, ValueError):
    """The model's reply is not the JSON that was asked for."""


class ChatClient:
    """Minimal chat-completions client (``POST {base_url}/chat/completions``) with retries and a disk cache."""

    def __init__(self, *, base_url: str, model: str, api_key: str | None, cache_dir: str | Path | None = None,
                 timeout: float = 60.0, max_retries: int = 4, backoff: float = 1.0):
        self.base_url, self.model = base_url.rstrip("/"), model
        self._api_key = api_key
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self.timeout, self.max_retries, self.backoff = timeout, max_retries, backoff

    @classmethod
    def from_env(cls, *, model: str | None = None, base_url: str | None = None, cache_dir: str | None = None):
        """A client from ``EGOTRAJ_LLM_API_KEY`` / ``EGOTRAJ_LLM_BASE_URL`` (or the ``OPENAI_*`` names)."""
        key = os.environ.get("EGOTRAJ_LLM_API_KEY") or os.environ.get("OPENAI_API_KEY")
        url = base_url or os.environ.get("EGOTRAJ_LLM_BASE_URL") or os.environ.get("OPENAI_BASE_URL")
        if not key and not url:
            raise LLMError("the LLM backend needs EGOTRAJ_LLM_API_KEY (or OPENAI_API_KEY) and optionally "
                           "EGOTRAJ_LLM_BASE_URL for an OpenAI-compatible server; or choose an offline backend")
        return cls(base_url=url or "https://api.openai.com/v1", model=model or os.environ.get(
            "EGOTRAJ_LLM_MODEL", "gpt-4o"), api_key=key, cache_dir=cache_dir or os.environ.get("EGOTRAJ_LLM_CACHE"))

    def __repr__(self) -> str:  # never show the key
        """The client without its key."""
        return f"ChatClient(base_url={self.base_url!r}, model={self.model!r}, api_key={'***' if self._api_key else None})"

    def redact(self, text: str) -> str:
        """``text`` with the API key replaced by ``***`` (an endpoint may echo it in an error or a reply)."""
        return text.replace(self._api_key, "***") if self._api_key else text

    def _post(self, body: bytes) -> dict:
        headers = {"Content-Type": "application/json"}
        if self._api_key:
            headers["Authorization"] = f"Bearer {self._api_key}"
        last = ""
        for attempt in range(self.max_retries + 1):
            req = urllib.request.Request(f"{self.base_url}/chat/completions", data=body, headers=headers)
            try:
                with urllib.request.urlopen(req, timeout=self.timeout) as r:
                    return json.loads(r.read())
            except urllib.error.HTTPError as e:
                if e.code != 429 and e.code < 500:
                    body = self.redact(e.read()[:300].decode("utf-8", "replace"))
                    raise LLMError(f"chat endpoint {self.base_url} answered HTTP {e.code}: {body[:200]!r}") from None
                last = f"HTTP {e.code}"
            except (urllib.error.URLError, TimeoutError, ConnectionError) as e:
                last = self.redact(f"{type(e).__name__}: {getattr(e, 'reason', e)}")
            if attempt < self.max_retries:
                time.sleep(self.backoff * 2**attempt)
        raise LLMError(f"chat endpoint {self.base_url} failed after {self.max_retries + 1} tries ({last})")

    def chat_json(self, messages: list[dict], **options) -> dict:
        """Send messages, return the reply parsed as a JSON object (cached by request hash)."""
        payload = {"model": self.model, "messages": messages, "temperature": 0,
                   "response_format": {"type": "json_object"}, **options}
        body = json.dumps(payload, sort_keys=True).encode()
        key = hashlib.sha256(body).hexdigest()
        cached = self.cache_dir / f"{key}.json" if self.cache_dir else None
        if cached is not None and cached.exists():
            return json.loads(cached.read_text())
        reply = self._post(body)
        try:
            text = self.redact(str(reply["choices"][0]["message"]["content"]))
        except (KeyError, IndexError, TypeError):
            raise LLMResponseError(f"reply has no choices[0].message.content: {self.redact(str(reply))[:200]}") from None
        try:
            obj = json.loads(text)
        except (json.JSONDecodeError, TypeError):
            raise LLMResponseError(f"model reply is not JSON: {str(text)[:200]!r}") from None
        if not isinstance(obj, dict):
            raise LLMResponseError(f"model reply is JSON but not an object: {str(text)[:200]!r}")
        if cached is not None:
            cached.parent.mkdir(parents=True, exist_ok=True)
            tmp = cached.with_suffix(".tmp")
            tmp.write_text(json.dumps(obj, sort_keys=True))
            os.replace(tmp, cached)
        return obj


def _require(obj: dict, key: str, kind: type | tuple) -> object:
    if key not in obj or not isinstance(obj[key], kind) or isinstance(obj[key], bool) != (kind is bool):
        raise LLMResponseError(f"reply field '{key}' must be {getattr(kind, '__name__', kind)}, got {obj.get(key)!r}")
    return obj[key]


def object_rigidity(client: ChatClient, text: str, object_name: str | None = None) -> tuple[str, bool]:
    """The paper's first stage: object name and rigidity from the description (few-shot, no images)."""
    user = text if not object_name else f"{text}\n(The object is: {object_name})"
    obj = client.chat_json([{"role": "system", "content": OBJECT_PROMPT}, {"role": "user", "content": user}])
    return str(_require(obj, "object", str)), bool(_require(obj, "rigid", bool))


def draw_index(frame: np.ndarray, index: int) -> np.ndarray:
    """The frame with its index drawn in the top-left corner (as the paper's Fig. of indexed frames)."""
    import cv2

    img = np.ascontiguousarray(frame[..., ::-1]).copy()
    s = max(0.6, img.shape[0] / 300)
    cv2.putText(img, str(index), (int(8 * s), int(30 * s)), cv2.FONT_HERSHEY_SIMPLEX, s, (0, 0, 0), int(4 * s))
    cv2.putText(img, str(index), (int(8 * s), int(30 * s)), cv2.FONT_HERSHEY_SIMPLEX, s, (255, 255, 255), int(2 * s))
    return img[..., ::-1]


def _image_part(rgb: np.ndarray) -> dict:
    from egotraj_builders.images import jpeg_bytes

    data = base64.b64encode(jpeg_bytes(rgb, 85)).decode()
    return {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64," + data}}


def _indexed_frames(frames, header: str, max_frames: int) -> tuple[np.ndarray, list[dict]]:
    """Frames sampled for a vision prompt.

    Up to ``max_frames`` evenly spaced frames with their index drawn on them, as message content after
    ``header``; returns the picked frame indices too.
    """
    pick = np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round().astype(int)
    content = [{"type": "text", "text": header}]
    content += [_image_part(draw_index(frames[i], k)) for k, i in enumerate(pick)]
    return pick, content


def _span(obj: dict, pick: np.ndarray, times) -> tuple[float, float]:
    """The reply's ``start`` / ``end`` frame numbers (indices into ``pick``) as seconds."""
    start, end = int(_require(obj, "start", int)), int(_require(obj, "end", int))
    if not 0 <= start <= end < len(pick):
        raise LLMResponseError(f"reply start/end must satisfy 0 <= start <= end < {len(pick)}, got {start}, {end}")
    return float(times[pick[start]]), float(times[pick[end]])


def localize_action(client: ChatClient, frames, times, text: str, object_name: str | None,
                    max_frames: int = 8) -> tuple[float, float]:
    """The paper's second stage: start and end (seconds) from up to ``max_frames`` indexed frames."""
    pick, content = _indexed_frames(frames, f"Action: {text}\nObject: {object_name or 'unknown'}", max_frames)
    obj = client.chat_json([{"role": "system", "content": LOCALIZE_PROMPT}, {"role": "user", "content": content}])
    return _span(obj, pick, times)


def describe_hot3d(client: ChatClient, frames, times, object_name: str, max_frames: int = 8):
    """HOT3D has no descriptions: ask for one about ``object_name``, with its start and end (seconds)."""
    pick, content = _indexed_frames(frames, f"Object: {object_name}", max_frames)
    obj = client.chat_json([{"role": "system", "content": HOT3D_PROMPT}, {"role": "user", "content": content}])
    desc = str(_require(obj, "description", str))
    return (desc, *_span(obj, pick, times))
