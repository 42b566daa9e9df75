"""``egotraj build`` / ``clips`` on raw roots as the releases have them (fisheye, MPS, no ground-truth sidecar),
with the real model backends: tiny random checkpoints from configs and a loopback chat-completions server.
The wiring is tested, not the accuracy."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")
pytest.importorskip("torch", reason="install egotraj[models]")

from egotraj_data.cli import main
from egotraj_data.records import from_sample
from egotraj_data.shards import iter_samples
from tests.builders.fake_chat import FakeChat, paper_answers

ENV_KEYS = ("EGOTRAJ_LLM_API_KEY", "OPENAI_API_KEY", "EGOTRAJ_LLM_BASE_URL", "OPENAI_BASE_URL",
            "EGOTRAJ_DETECTOR_MODEL", "EGOTRAJ_SAM_MODEL", "EGOTRAJ_DEPTH_MODEL", "EGOTRAJ_LLM_CACHE")


@pytest.fixture(scope="module")
def real_roots(raw, tmp_path_factory):
    root = tmp_path_factory.mktemp("release")
    for name in ("ee", "h"):
        shutil.copytree(raw / name, root / name, ignore=shutil.ignore_patterns("ground_truth"))
    return root


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from egotraj_builders.tiny import save_tiny_checkpoints

    return save_tiny_checkpoints(tmp_path_factory.mktemp("tiny"))


@pytest.fixture
def env(tiny, monkeypatch):
    """The environment a user sets for the real backends: checkpoints and an OpenAI-compatible endpoint."""
    for k in ENV_KEYS:
        monkeypatch.delenv(k, raising=False)
    chat = FakeChat(paper_answers)
    for k, v in tiny.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("EGOTRAJ_LLM_BASE_URL", chat.url)
    monkeypatch.setenv("EGOTRAJ_LLM_API_KEY", "sk-test-not-a-secret")
    yield chat
    chat.close()


def _records(out):
    return {r["key"]: r for p in sorted((out / "data").glob("*.tar")) for r in map(from_sample, iter_samples(p))}


def test_missing_checkpoints_and_endpoint_stop_the_build_before_any_clip(real_roots, tmp_path, monkeypatch, capsys):
    for k in ENV_KEYS:
        monkeypatch.delenv(k, raising=False)
    out = tmp_path / "ds"
    args = ["build", "all", "--egoexo4d", str(real_roots / "ee"), "--hot3d", str(real_roots / "h"), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "egoexo4d (real data): stage 'rigidity' backend 'llm'" in err[0]
    assert "EGOTRAJ_LLM_API_KEY" in err[0]
    assert not out.exists()  # nothing written, nothing processed
    monkeypatch.setenv("EGOTRAJ_LLM_API_KEY", "sk-x")
    assert main(args) == 2
    assert "stage 'segment' backend 'grounded_sam': segmentation 'grounded_sam' detector is not set: set " \
           "EGOTRAJ_DETECTOR_MODEL" in capsys.readouterr().err


def test_bad_backend_overrides_stop_the_build_too(real_roots, tmp_path, env, capsys):
    bad = tmp_path / "b.yaml"
    bad.write_text("depth: {backend: depth_anything, params: {modle: x}}\n")
    assert main(["build", "hot3d", "--root", str(real_roots / "h"), "--out", str(tmp_path / "ds"),
                 "--backends", str(bad)]) == 2
    assert "unknown parameter 'modle'" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


def test_real_backends_build_samples_and_clips_reproduce_them(real_roots, tmp_path, env, capsys):
    out = tmp_path / "ds"
    over = tmp_path / "gsam.yaml"  # a tiny random detector scores low: keep its boxes
    over.write_text("egoexo4d:\n  segment: {backend: grounded_sam, params: {box_threshold: 0.0, text_threshold: 0.0}}\n")
    assert main(["build", "all", "--egoexo4d", str(real_roots / "ee"), "--hot3d", str(real_roots / "h"),
                 "--out", str(out), "--backends", str(over), "--min-displacement", "0"]) == 0
    recs = _records(out)
    fails = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert recs, fails
    for f in fails:  # drops are the data's (curation), never the configuration's
        assert f["stage"] in ("rigidity", "segment", "track", "camera") or f["stage"].split(" ")[0] in (
            "segment", "depth", "track", "camera", "calibrate", "motion"), f
        assert "needs" not in f["reason"] and "not set" not in f["reason"], f
    backends = {json.loads(r["backends"])["depth"] for r in recs.values()}
    assert backends == {"depth_anything"}
    hot = [r for r in recs.values() if r["source"] == "hot3d"]
    assert hot and all(r["action_description"].startswith("C lifts the") for r in hot)  # the LLM's description
    # the same window as a clip directory, then `egotraj extract` on it: the build's trajectory
    clips = tmp_path / "clips"
    assert main(["clips", "hot3d", "--root", str(real_roots / "h"), "--out", str(clips), "--min-displacement", "0"]) == 0
    key = hot[0]["key"]
    d = clips / key
    assert {"rgb", "intrinsics.json", "meta.json", "frames.json", "camera_poses.json", "object_poses.json",
            "mask.png"} <= {p.name for p in d.iterdir()}
    assert main(["extract", str(d), "--camera-poses", str(d / "camera_poses.json"), "--out", str(tmp_path / "t.json")]) == 0
    doc = json.loads((tmp_path / "t.json").read_text())
    for k in ("positions", "rotvecs", "camera_poses"):
        np.testing.assert_allclose(np.asarray(doc[k], np.float32), hot[0][k], atol=1e-6, err_msg=k)
    assert doc["frames"] == hot[0]["frame_indices"].tolist()
    meta = json.loads((d / "meta.json").read_text())
    assert meta["key"] == key and meta["description"] == hot[0]["action_description"]
    assert not any("sk-test-not-a-secret" in p.read_text(errors="ignore") for p in out.rglob("*.json*"))
