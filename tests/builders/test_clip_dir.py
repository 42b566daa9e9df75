"""The clip-directory contract: reading what ``write_clip_dir`` wrote, and the typed :class:`Clip` operations."""

from __future__ import annotations

import json

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2", reason="install egotraj[build]")

from egotraj_builders.clip import Clip, Truth  # noqa: E402
from egotraj_builders.clip_dir import read_clip, write_clip_dir  # noqa: E402

from egotraj_data.geometry import rpy_to_matrix, se3  # noqa: E402


def _clip(T=5, H=24, W=32, seed=0) -> Clip:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (T, H, W, 3), dtype=np.uint8)
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])
    world = np.stack([se3(rpy_to_matrix(np.array([0.01 * t, 0.02, -0.01 * t])), np.array([0.1 + 0.01 * t, 0, 0]))
                      for t in range(T)])
    mask = np.zeros((H, W), bool)
    mask[8:14, 10:20] = True
    depth = rng.uniform(0.4, 1.2, (T, H, W)).astype(np.float32)
    return Clip(rgb, K, 10.0 + np.arange(T) / 20, 100 + 3 * np.arange(T), 20.0, depth=depth, mask=mask,
                T_world_camera=world, action="C lifts the cup.", object_name="cup", timestamp=10.1,
                box=(8.0, 6.0, 22.0, 16.0))


def test_write_then_read_gives_the_same_clip(tmp_path):
    clip = _clip()
    d = write_clip_dir(tmp_path / "c", clip, {"key": "k1"})
    back = read_clip(d, camera_poses=d / "camera_poses.json")
    np.testing.assert_array_equal(back.rgb, clip.rgb)  # PNG frames: lossless
    np.testing.assert_allclose(back.depth, clip.depth, atol=5e-4)  # millimetre PNG
    np.testing.assert_array_equal(back.mask, clip.mask)
    np.testing.assert_array_equal(back.frames, clip.frames)
    np.testing.assert_allclose(back.times, clip.times)
    np.testing.assert_allclose(back.camera_poses, clip.camera_poses, atol=1e-12)
    np.testing.assert_array_equal(back.K, clip.K)
    assert (back.action, back.object_name, back.timestamp, back.box) == (clip.action, "cup", 10.1, clip.box)
    assert json.loads((d / "meta.json").read_text())["key"] == "k1"
    assert not list(tmp_path.glob("*.tmp*"))


def test_select_keeps_frames_and_rebases_poses():
    clip = _clip()
    sub = clip.select([1, 2, 4])
    assert sub.n_frames == 3 and sub.frames.tolist() == [103, 106, 112] and sub.mask is None
    np.testing.assert_allclose(sub.camera_poses[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(sub.camera_poses, np.linalg.inv(clip.camera_poses[1]) @ clip.camera_poses[[1, 2, 4]],
                               atol=1e-12)
    assert clip.in_span(10.0, 10.06).n_frames == 2
    with pytest.raises(ValueError, match="holds 1 frame"):
        clip.in_span(10.1, 10.11)
    with pytest.raises(ValueError, match="increasing"):
        clip.select([2, 1])


def test_per_frame_masks_and_truth_follow_the_selection():
    clip = _clip()
    masks = np.zeros((5, 24, 32), bool)
    masks[3, 1:4, 1:4] = True
    inst = np.zeros((5, 24, 32), np.uint8)
    inst[:, 5:9, 5:9] = 7
    inst[3, 0, 0] = 9
    c = Clip(clip.rgb, clip.K, clip.times, clip.frames, masks=masks, mask=masks[0],
             truth=Truth(instances=inst, object_instance=7, hand_instance=9))
    sub = c.select([3, 4])
    np.testing.assert_array_equal(sub.mask, masks[3])
    assert sub.truth.mask.sum() == 16 and sub.truth.dynamic[0, 0, 0] and not sub.truth.dynamic[1].any()


def test_a_lead_in_is_written_before_the_action_and_read_back_apart(tmp_path):
    full = _clip(T=7)
    clip = full.in_span(10.1, 10.3, lead_in_s=0.1)
    assert clip.frames.tolist() == [106, 109, 112, 115, 118] and clip.lead_in.frames.tolist() == [100, 103]
    assert clip.lead_in.mask is None and clip.lead_in.lead_in is None
    np.testing.assert_allclose(clip.lead_in.T_world_camera, full.T_world_camera[:2])
    assert full.in_span(10.1, 10.3).lead_in is None  # none asked for
    clip = type(clip)(**{**clip.__dict__, "mask": full.mask})  # the first action frame's mask
    d = write_clip_dir(tmp_path / "c", clip)
    assert json.loads((d / "meta.json").read_text())["lead_in_frames"] == 2
    back = read_clip(d, camera_poses=d / "camera_poses.json")
    assert back.frames.tolist() == clip.frames.tolist() and back.lead_in.frames.tolist() == [100, 103]
    np.testing.assert_array_equal(back.lead_in.rgb, full.rgb[:2])
    np.testing.assert_array_equal(back.mask, full.mask)
    np.testing.assert_allclose(back.camera_poses, clip.camera_poses, atol=1e-12)  # rebased to the first action frame
    lead_in_first = np.linalg.inv(back.T_world_camera[0]) @ back.lead_in.T_world_camera
    np.testing.assert_allclose(lead_in_first, np.linalg.inv(full.T_world_camera[2]) @ full.T_world_camera[:2],
                               atol=1e-9)
    assert back.select([0, 1]).lead_in is not None and back.select([1, 2]).lead_in is None


@pytest.mark.parametrize("value", [6, -1, True, 1.5])
def test_a_bad_lead_in_count_names_the_file_and_the_field(tmp_path, value):
    from egotraj_builders.clip import ClipError

    d = write_clip_dir(tmp_path / "c", _clip(T=7))
    meta = json.loads((d / "meta.json").read_text())
    (d / "meta.json").write_text(json.dumps({**meta, "lead_in_frames": value}))
    with pytest.raises(ClipError, match=r"meta\.json.*'lead_in_frames'"):
        read_clip(d)
