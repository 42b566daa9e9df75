"""The OpenAI-compatible client against a real loopback HTTP server speaking chat completions."""

from __future__ import annotations

import numpy as np
import pytest
from egotraj_builders.llm import ChatClient, LLMError, LLMResponseError, localize_action, object_rigidity

from tests.builders.fake_chat import FakeChat


@pytest.fixture
def fake():
    f = FakeChat()
    yield f
    f.close()


def client(fake, tmp_path, **kw):
    return ChatClient(base_url=fake.url, model="gpt-4o", api_key="sk-secret-123", cache_dir=tmp_path / "cache",
                      backoff=0.01, **kw)


def test_object_and_rigidity_roundtrip_with_key_never_cached(fake, tmp_path):
    fake.replies = [(200, '{"object": "mug", "rigid": true}')]
    c = client(fake, tmp_path)
    assert object_rigidity(c, "C picks up the mug from the table.") == ("mug", True)
    req = fake.requests[0]
    assert req["path"] == "/v1/chat/completions" and req["auth"] == "Bearer sk-secret-123"
    assert req["body"]["messages"][0]["role"] == "system" and "rigid" in req["body"]["messages"][0]["content"]
    # cached: a second identical request does not reach the server
    assert object_rigidity(c, "C picks up the mug from the table.") == ("mug", True)
    assert len(fake.requests) == 1
    cache_text = "".join(p.read_text() for p in (tmp_path / "cache").iterdir())
    assert "sk-secret" not in cache_text and "sk-secret" not in repr(c)


def test_retries_on_429_and_5xx_then_succeeds(fake, tmp_path):
    fake.replies = [(429, "{}"), (503, "{}"), (200, '{"object": "towel", "rigid": false}')]
    assert object_rigidity(client(fake, tmp_path), "C folds the towel.") == ("towel", False)
    assert len(fake.requests) == 3


def test_gives_up_after_retries_and_does_not_retry_4xx(fake, tmp_path):
    fake.replies = [(500, "{}")] * 3
    with pytest.raises(LLMError, match="failed after 3 tries"):
        object_rigidity(client(fake, tmp_path, max_retries=2), "C opens the lid.")
    fake.requests.clear()
    fake.replies = [(401, "{}")]
    with pytest.raises(LLMError, match="HTTP 401"):
        object_rigidity(client(fake, tmp_path), "C opens the jar.")
    assert len(fake.requests) == 1


@pytest.mark.parametrize("content,match", [("not json", "not JSON"), ('["a"]', "not an object"),
                                           ('{"object": "mug"}', "'rigid' must be bool"),
                                           ('{"object": "mug", "rigid": "yes"}', "'rigid' must be bool")])
def test_strict_json_parsing(fake, tmp_path, content, match):
    fake.replies = [(200, content)]
    with pytest.raises(LLMResponseError, match=match):
        object_rigidity(client(fake, tmp_path), f"C moves the mug {match}.")


def test_localize_sends_indexed_frames_and_maps_back_to_seconds(fake, tmp_path):
    frames = np.zeros((20, 32, 32, 3), np.uint8)
    times = np.arange(20) / 20.0
    fake.replies = [(200, '{"start": 2, "end": 5}')]
    start, end = localize_action(client(fake, tmp_path), frames, times, "C lifts the cup.", "cup")
    content = fake.requests[0]["body"]["messages"][1]["content"]
    images = [p for p in content if p["type"] == "image_url"]
    assert len(images) == 8 and images[0]["image_url"]["url"].startswith("data:image/jpeg;base64,")
    pick = np.linspace(0, 19, 8).round().astype(int)
    assert (start, end) == (times[pick[2]], times[pick[5]])
    fake.replies = [(200, '{"start": 6, "end": 3}')]
    with pytest.raises(LLMResponseError, match="start <= end"):
        localize_action(client(fake, tmp_path), frames, times, "C lifts the mug.", "mug")


def test_from_env_needs_a_key_or_url(monkeypatch):
    for v in ("EGOTRAJ_LLM_API_KEY", "OPENAI_API_KEY", "EGOTRAJ_LLM_BASE_URL", "OPENAI_BASE_URL"):
        monkeypatch.delenv(v, raising=False)
    with pytest.raises(LLMError, match="EGOTRAJ_LLM_API_KEY"):
        ChatClient.from_env()
