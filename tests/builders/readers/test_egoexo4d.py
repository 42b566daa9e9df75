"""The Ego-Exo4D reader on a synthetic raw root in the real layout: selection, splits, frames."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.readers.egoexo4d import EgoExo4DReader


def test_egoexo4d_reader_filters_as_the_paper(raw, tmp_path):
    ee = tmp_path / "ee"
    shutil.copytree(raw / "ee", ee, ignore=shutil.ignore_patterns("*.mp4", "ground_truth"))
    takes = json.loads((ee / "takes.json").read_text())
    takes[0]["parent_task_name"] = "Soccer"  # a scenario the paper drops
    (ee / "takes.json").write_text(json.dumps(takes))
    splits = EgoExo4DReader(ee)._split_generators()
    tasks = [t for ts in splits.values() for t in ts]
    assert tasks and all(t.take_uid != takes[0]["take_uid"] for t in tasks)
    assert not any("quickly" in t.text for t in tasks)  # the rejected annotation's copies
    assert not any(t.text.startswith("The man") for t in tasks)  # subject "O"
    assert {t.meta["ego_cam"] for t in tasks} == {"aria01", "aria02"}
    assert all(t.end_s - t.start_s == pytest.approx(4.0) for t in tasks if t.start_s > 0)
    train = {t.take_uid for t in splits.get("train", [])}
    val = {t.take_uid for t in splits.get("validation", [])}
    assert not train & val


def test_egoexo4d_clip_matches_the_generator_truth(raw):
    reader = EgoExo4DReader(raw / "ee")
    task = next(t for ts in reader._split_generators().values() for t in ts)
    clip = reader.load_clip(task)
    gt = json.loads((Path(task.sidecar) / "gt.json").read_text())
    assert clip.rgb.shape[1:] == (128, 128, 3) and len(clip.rgb) == 81  # 4 s at 20 fps, inclusive
    np.testing.assert_allclose(clip.K[0, 0], gt["intrinsics"]["fx"])
    assert np.all(np.diff(clip.frames) >= 1) and clip.truth.depth.shape == (81, 128, 128)
    np.testing.assert_allclose(clip.times, task.start_s + np.arange(81) / 20.0)
    act = min(gt["actions"], key=lambda a: abs(a["timestamp"] - task.timestamp))
    assert task.text == act["text"] == clip.action
