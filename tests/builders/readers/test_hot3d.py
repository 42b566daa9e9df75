"""The HOT3D readers: the clips layout (windows, object choice, poses) and the sequence CSV layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.readers.hot3d import Hot3DClipsReader, read_pose_csv


def test_hot3d_pose_csv_is_w_first(tmp_path):
    p = tmp_path / "dynamic_objects.csv"
    p.write_text("object_uid,timestamp[ns],t_wo_x[m],t_wo_y[m],t_wo_z[m],q_wo_w,q_wo_x,q_wo_y,q_wo_z\n"
                 "7,200,1,2,3,0.7071068,0.7071068,0,0\n7,100,0,0,0,1,0,0,0\n8,100,,,,,,,\n")
    poses = read_pose_csv(p)
    ts, T = poses["7"]
    assert ts.tolist() == [100, 200] and "8" not in poses
    np.testing.assert_allclose(T[1][:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-6)  # 90 deg about x
    np.testing.assert_allclose(T[1][:3, 3], [1, 2, 3])


def test_hot3d_windows_pick_the_most_displaced_object(raw):
    tasks = Hot3DClipsReader(raw / "h")._split_generators()["test"]
    gt = json.loads((raw / "h" / "ground_truth" / "clip-000001" / "gt.json").read_text())
    assert len(tasks) == 1
    assert tasks[0].meta["bop_id"] == str(gt["bop_ids"][gt["actions"][0]["body"]])


def test_hot3d_clip_carries_the_poses_in_the_first_camera(raw):
    reader = Hot3DClipsReader(raw / "h")
    task = reader._split_generators()["test"][0]
    clip = reader.load_clip(task)
    sc = raw / "h" / "ground_truth" / "clip-000001"
    gt = json.loads((sc / "gt.json").read_text())
    with np.load(sc / "poses.npz") as z:
        cam, objs = z["camera"][clip.frames], z["objects"][clip.frames]
    body = next(i for i, r in enumerate(gt["instances"]) if r["name"] == gt["actions"][0]["body"])
    np.testing.assert_allclose(clip.camera_poses, np.linalg.inv(cam[0]) @ cam, atol=1e-6)
    np.testing.assert_allclose(clip.object_poses, np.linalg.inv(cam[0]) @ objs[:, body], atol=1e-6)
    assert clip.masks.shape == clip.rgb.shape[:3] and clip.mask.any()
