"""Builds under faults: bad annotations, secrets echoed by an endpoint, ``kill -9`` of a parallel build."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.build import BuildConfig, build

from egotraj_data.cli import main
from tests.builders.fake_chat import FakeChat
from tests.reliability.conftest import BUILD_READERS

SECRET = "sk-live-0123456789abcdef-SECRET"


def shard_bytes(root):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((root / "data").glob("*.tar"))}


@pytest.mark.parametrize("case,match", [
    ("nan_ts", "description 0: field 'timestamp' must be seconds >= 0, got nan"),
    ("neg_ts", "description 0: field 'timestamp' must be seconds >= 0, got -1.5"),
    ("no_text", "description 0: field 'text' must be a non-empty string"),
    ("takes_json", "takes.json: not valid JSON"),
    ("ann_json", "atomic_descriptions_train.json: not valid JSON"),
    ("ann_shape", "atomic_descriptions_train.json: needs an 'annotations' mapping"),
])
def test_bad_annotations_stop_the_build_naming_the_file(raw_copy, tmp_path, capsys, case, match):
    ee = raw_copy / "ee"
    ann_path = ee / "annotations" / "atomic_descriptions_train.json"
    if not ann_path.exists():
        ann_path = ee / "annotations" / "atomic_descriptions_val.json"
        match = match.replace("_train", "_val")
    if case == "takes_json":
        (ee / "takes.json").write_text("[{")
    elif case == "ann_json":
        ann_path.write_text("{")
    elif case == "ann_shape":
        ann_path.write_text('{"annotations": []}')
    else:
        ann = json.loads(ann_path.read_text())
        a = next(x for x in next(iter(ann["annotations"].values())) if not x["rejected"])
        d = next(d for d in a["descriptions"] if d.get("subject", d.get("narration_subject")) == "C")
        a["descriptions"] = [d] + [x for x in a["descriptions"] if x is not d]
        if case == "no_text":
            d["text"] = ""
        else:
            d["timestamp"] = float("nan") if case == "nan_ts" else -1.5
        ann_path.write_text(json.dumps(ann))  # NaN is written as the JSON extension NaN, as Python reads it
    assert main(["build", "egoexo4d", "--root", str(ee), "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err


def test_an_endpoint_echoing_the_key_leaks_it_nowhere(raw_copy, tmp_path, monkeypatch, capfd):
    from egotraj_builders.tiny import save_tiny_checkpoints

    for k, v in save_tiny_checkpoints(tmp_path / "tiny").items():
        monkeypatch.setenv(k, v)
    chat = FakeChat()
    chat.replies = [(401, f"invalid api key {SECRET}")] * 50  # the error body repeats the key
    monkeypatch.setenv("EGOTRAJ_LLM_BASE_URL", chat.url)
    monkeypatch.setenv("EGOTRAJ_LLM_API_KEY", SECRET)
    monkeypatch.setenv("EGOTRAJ_LLM_CACHE", str(tmp_path / "llm-cache"))
    real = tmp_path / "real"
    shutil.copytree(raw_copy / "ee", real, ignore=shutil.ignore_patterns("ground_truth"))
    out = tmp_path / "ds"
    try:
        assert main(["build", "egoexo4d", "--root", str(real), "--out", str(out)]) == 5  # every clip fails
    finally:
        chat.close()
    printed = "".join(capfd.readouterr())
    fails = (out / "failures.jsonl").read_text()
    assert "HTTP 401" in fails and "***" in fails
    stored = [p.read_text(errors="ignore") for p in out.rglob("*") if p.is_file() and p.suffix in (".json", ".jsonl", ".md")]
    stored += [p.read_text(errors="ignore") for p in (tmp_path / "llm-cache").rglob("*") if p.is_file()]
    assert SECRET not in printed and not any(SECRET in s for s in stored)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:  # gone between the two looks
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_a_parallel_build_leaves_no_workers_and_resumes_identically(tiny_raw, tmp_path):
    ref = tmp_path / "ref"
    build(ref, egoexo4d=tiny_raw / "ee", hot3d=tiny_raw / "h", cfg=BuildConfig(shard_maxcount=4, plots=False, readers=BUILD_READERS))
    target = tmp_path / "killed"
    code = ("from egotraj_builders.build import build, BuildConfig;"
            f"build({str(target)!r}, egoexo4d={str(tiny_raw / 'ee')!r}, hot3d={str(tiny_raw / 'h')!r}, workers=2, "
            f"cfg=BuildConfig(shard_maxcount=4, plots=False, readers={BUILD_READERS!r}))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    work = target / ".work" / "clips"
    deadline = time.time() + 180
    while time.time() < deadline and not list(work.glob("*/*.json")):
        time.sleep(0.05)
    children = [int(p) for p in subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True)
                .stdout.split() if int(p) != proc.pid]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert children, "the build had no worker processes to orphan"
    deadline = time.time() + 3.0  # the workers must go by themselves, within 3 s
    while time.time() < deadline and any(_alive(p) for p in children):
        time.sleep(0.05)
    left = [p for p in children if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"orphaned workers still running: {left}"
    done = len(list(work.glob("*/*.json")))
    summary = build(target, egoexo4d=tiny_raw / "ee", hot3d=tiny_raw / "h", workers=2,
                    cfg=BuildConfig(shard_maxcount=4, plots=False, readers=BUILD_READERS))
    reused = sum(summary[s]["reused"] for s in ("egoexo4d", "hot3d"))
    redone = sum(summary[s]["ok"] + summary[s]["failed"] for s in ("egoexo4d", "hot3d"))
    assert reused == done >= 1 and redone >= 1, summary  # work was left, and the resume did it
    # killed in parallel, resumed in parallel: byte-identical to the serial build
    assert shard_bytes(target) == shard_bytes(ref)
