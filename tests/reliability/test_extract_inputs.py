"""``egotraj extract`` on bad inputs: exit 2 with one line naming the file and the field, and no trajectory."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2", reason="install egotraj[build]")
pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_data.cli import main  # noqa: E402


def _poses(clip_dir):
    return np.asarray(json.loads((clip_dir / "ground_truth.json").read_text())["camera_poses"])


def _edit(case, d, poses_path):
    P = _poses(d)
    if case == "scale":
        P[1:, :3, :3] *= 2.0
    elif case == "bottom_row":
        P[3, 3, 2] = 0.5
    elif case == "far":
        P[5, :3, 3] = 1e6
    elif case == "not_first":
        P = P @ np.linalg.inv(P[1])
    elif case == "ragged":
        poses_path.write_text(json.dumps([P[0].tolist(), P[1][:3].tolist()]))
        return
    elif case == "strings":
        poses_path.write_text(json.dumps([[["a"] * 4] * 4] * len(P)))
        return
    elif case == "principal":
        k = json.loads((d / "intrinsics.json").read_text())
        k["cx"] = 5000.0
        (d / "intrinsics.json").write_text(json.dumps(k))
    elif case == "truncated":
        p = d / "rgb" / "000003.jpg"
        p.write_bytes(p.read_bytes()[:-300])
    elif case == "gap":
        (d / "rgb" / "000004.jpg").unlink()
    elif case.startswith("fps"):
        m = json.loads((d / "meta.json").read_text())
        m.pop("fps") if case == "fps_absent" else m.update(fps={"fps0": 0, "fps_neg": -20, "fps_str": "20"}[case])
        (d / "meta.json").write_text(json.dumps(m))
    elif case == "one_frame":
        for p in sorted((d / "rgb").glob("*"))[1:]:
            p.unlink()
        shutil.rmtree(d / "depth")
    elif case == "meta_type":
        m = json.loads((d / "meta.json").read_text())
        m["box"] = "0 0 10 10"
        (d / "meta.json").write_text(json.dumps(m))
    elif case == "object_npy":
        shutil.rmtree(d / "depth")
        (d / "depth").mkdir()
        n = len(list((d / "rgb").glob("*.jpg")))
        for i in range(n):
            np.save(d / "depth" / f"{i:06d}.npy", np.array([{"a": 1}] * 4, dtype=object), allow_pickle=True)
    elif case == "depth_shape":
        np.save(d / "depth" / "000000.npy", np.ones((10, 20), np.float32))
        (d / "depth" / "000000.png").unlink()
    poses_path.write_text(json.dumps(P.tolist()))


CASES = {
    "scale": "camera_poses.json: camera poses: pose 1: rotation block is not a rotation",
    "bottom_row": "camera_poses.json: camera poses: pose 3: bottom row must be [0, 0, 0, 1]",
    "far": "camera_poses.json: camera poses: pose 5: translation 1.73e+06 m exceeds 100 m",
    "not_first": "camera_poses.json: camera poses: the first pose must be the identity",
    "ragged": "camera_poses.json: camera poses must be numbers of shape",
    "strings": "camera_poses.json: camera poses must be numbers of shape",
    "principal": "intrinsics.json: field 'cx' = 5000.0 is far outside the 96x96 image",
    "truncated": "rgb/000003.jpg: truncated JPEG",
    "gap": "rgb/000004.jpg: missing (frames must be numbered",
    "fps0": "meta.json: field 'fps' must be a positive number (Hz), got 0",
    "fps_neg": "meta.json: field 'fps' must be a positive number (Hz), got -20",
    "fps_str": "meta.json: field 'fps' must be int or float, got str",
    "fps_absent": "meta.json: field 'fps' must be a positive number (Hz), got None",
    "one_frame": "rgb: 1 frame(s); a clip needs at least 2",
    "meta_type": "meta.json: field 'box' must be list, got str",
    "object_npy": "depth/000000.npy: cannot read depth (ValueError: Object arrays cannot be loaded",
    "depth_shape": "depth/000000.npy: depth is 20x10 pixels",
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(clip_dir, tmp_path, capsys, case):
    d = tmp_path / "c"
    shutil.copytree(clip_dir, d)
    poses = tmp_path / "camera_poses.json"
    _edit(case, d, poses)
    out = tmp_path / "t.json"
    assert main(["extract", str(d), "--camera-poses", str(poses), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and CASES[case] in err, err
    assert not out.exists()


@pytest.mark.parametrize("case", ["no_depth_after_first", "full_mask"])
def test_degenerate_inputs_are_dropped_with_a_reason_not_a_traceback(clip_dir, tmp_path, capsys, case):
    d = tmp_path / "c"
    shutil.copytree(clip_dir, d)
    if case == "no_depth_after_first":
        for p in sorted((d / "depth").glob("*.png"))[1:]:
            cv2.imwrite(str(p), np.zeros((96, 96), np.uint16))
    else:
        cv2.imwrite(str(d / "mask.png"), np.full((96, 96), 255, np.uint8))
    out = tmp_path / "t.json"
    out.write_text("{}")  # a stale output of an earlier run: removed, not left to look valid
    code = main(["extract", str(d), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 4 and len(err.splitlines()) == 1 and "dropped at stage" in err and "Traceback" not in err, err
    assert "no trajectory written" in err and not out.exists()


def test_invalid_backends_yaml_is_named(clip_dir, tmp_path, capsys):
    bad = tmp_path / "b.yaml"
    bad.write_text("depth: [oracle\n")
    assert main(["extract", str(clip_dir), "--backends", str(bad), "--out", str(tmp_path / "t.json")]) == 2
    assert "b.yaml: not valid YAML at line" in capsys.readouterr().err
