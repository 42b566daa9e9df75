"""The HOT3D readers: the clips layout (FISHEYE624 images and masks, Quest 3 skipped, windows, poses, upright
frames) against the synthetic truth, and the sequence CSV layout."""

from __future__ import annotations

import io
import json
import shutil
import tarfile

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.readers.hot3d import Hot3DClipsReader, read_pose_csv
from egotraj_builders.synthetic.world import TakeConfig, sample_take

from egotraj_data.geometry import geodesic_angle
from tests.builders.conftest import release_copy


@pytest.fixture(scope="module")
def real(raw, tmp_path_factory):
    return release_copy(raw, "h", tmp_path_factory)


def _truth(raw, frames):
    sc = raw / "h" / "ground_truth" / "clip-000001"
    gt = json.loads((sc / "gt.json").read_text())
    with np.load(sc / "poses.npz") as z:
        cam, objs = z["camera"][frames], z["objects"][frames]
    body = next(i for i, r in enumerate(gt["instances"]) if r["name"] == gt["actions"][0]["body"])
    return gt, cam, objs[:, body]


def test_hot3d_pose_csv_is_w_first(tmp_path):
    p = tmp_path / "dynamic_objects.csv"
    p.write_text("object_uid,timestamp[ns],t_wo_x[m],t_wo_y[m],t_wo_z[m],q_wo_w,q_wo_x,q_wo_y,q_wo_z\n"
                 "7,200,1,2,3,0.7071068,0.7071068,0,0\n7,100,0,0,0,1,0,0,0\n8,100,,,,,,,\n")
    poses = read_pose_csv(p)
    ts, T = poses["7"]
    assert ts.tolist() == [100, 200] and "8" not in poses
    np.testing.assert_allclose(T[1][:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-6)  # 90 deg about x
    np.testing.assert_allclose(T[1][:3, 3], [1, 2, 3])


def test_windows_pick_the_most_displaced_object_and_skip_quest3(real, raw):
    reader = Hot3DClipsReader(real, min_displacement_m=0.0)
    tasks = reader._split_generators()["test"]
    gt, _, _ = _truth(raw, [0])
    assert len(tasks) == 1 and reader.skipped == {"Quest3 clips": 1}
    assert tasks[0].meta["bop_id"] == str(gt["bop_ids"][gt["actions"][0]["body"]])
    far = Hot3DClipsReader(real, min_displacement_m=tasks[0].meta["displacement_m"] + 0.01)
    assert far._split_generators()["test"] == [] and far.skipped["windows moving < min_displacement_m"] == 1


def test_poses_and_masks_of_a_clip_against_the_truth(real, raw):
    reader = Hot3DClipsReader(real, min_displacement_m=0.0)
    task = reader._split_generators()["test"][0]
    clip = reader.load_clip(task)
    gt, cam, obj = _truth(raw, clip.frames)
    truth = np.linalg.inv(cam[0]) @ cam
    assert np.abs(clip.camera_poses[:, :3, 3] - truth[:, :3, 3]).max() < 1e-3
    assert np.degrees(geodesic_angle(clip.camera_poses[:, :3, :3], truth[:, :3, :3])).max() < 0.05
    np.testing.assert_allclose(clip.object_poses, np.linalg.inv(cam[0]) @ obj, atol=1e-6)
    np.testing.assert_allclose(clip.times, clip.frames / 30.0)
    assert clip.masks.shape == clip.rgb.shape[:3] and clip.mask.any()
    if clip.box is not None:
        v, u = np.nonzero(clip.mask)
        x1, y1, x2, y2 = clip.box  # the amodal box covers the visible mask
        assert x1 <= u.min() + 1 and y1 <= v.min() + 1 and x2 >= u.max() - 1 and y2 >= v.max() - 1


def test_a_fisheye_mask_is_undistorted_and_turned_with_the_image():
    """HOT3D's RLE mask path at 448²: the reader's decoding + rectification of a fisheye instance mask against a
    pinhole render of the same instant from the upright camera: IoU >= 0.95 for every object of 600+ pixels
    (smaller ones are limited by the boundary pixels themselves, not the mapping: no centroid bias, 0.945 at 311)."""
    from egotraj_builders.readers.hot3d import _modal_mask
    from egotraj_builders.synthetic import aria_device as aria
    from egotraj_builders.synthetic.io import rle_encode
    from egotraj_builders.synthetic.render import Renderer

    size = 448
    take = sample_take(5, TakeConfig(width=size, height=size, actions=1))
    calib = {"projection_model_type": "CameraModelType.FISHEYE624", "image_width": size,
             "projection_params": aria.rgb_params(size).tolist()}
    rect = _reader().rectifier(None, calib, size)
    f = 40
    fish = take.render(f, Renderer(np.eye(3), size, size, ss=1, fisheye=aria.rgb_params(size)),
                       aria.sensor_poses(take.camera[f])).instance
    pin = take.render(f, Renderer(rect.K, size, size, ss=1), take.camera[f]).instance
    checked = 0
    for b in take.bodies:
        ref = pin == b.instance_id
        if ref.sum() < 600 or b.name in ("room", "table"):
            continue
        rle = {"masks_modal": {"214-1": {"height": size, "width": size, "rle": rle_encode(fish == b.instance_id)}}}
        got = rect.mask(_modal_mask(rle, (size, size)))
        iou = (got & ref).sum() / (got | ref).sum()
        assert iou >= 0.95, (b.name, iou, int(ref.sum()))
        checked += 1
    assert checked >= 2


def _reader():
    r = object.__new__(Hot3DClipsReader)
    r.pinhole_focal = 605.343
    return r


def test_a_pinhole_calibration_is_refused_naming_the_field(real, tmp_path):
    src = next((real / "train_aria").glob("*.tar"))
    root = tmp_path / "h"
    shutil.copytree(real, root, ignore=shutil.ignore_patterns("*.tar"))
    with tarfile.open(src) as tin, tarfile.open(root / "train_aria" / src.name, "w") as tout:
        for m in tin:
            data = tin.extractfile(m).read()
            if m.name.endswith("cameras.json"):
                d = json.loads(data)
                d["214-1"]["calibration"]["projection_model_type"] = "CameraModelType.PINHOLE"
                data = json.dumps(d).encode()
            m.size = len(data)
            tout.addfile(m, io.BytesIO(data))
    reader = Hot3DClipsReader(root, min_displacement_m=0.0)
    task = reader._split_generators()["test"][0]
    with pytest.raises(ValueError, match=r"clip-000001.tar: camera 214-1 field 'projection_model_type' must be"):
        reader.load_clip(task)
