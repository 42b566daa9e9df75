"""The extraction pipeline on synthetic clips: stages, accuracy, and one-line errors on bad input."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")
cv2 = pytest.importorskip("cv2", reason="install egotraj[build]")

from egotraj_builders.clip import ClipError, read_clip  # noqa: E402
from egotraj_builders.config import load_config  # noqa: E402
from egotraj_builders.pipeline import extract  # noqa: E402
from egotraj_builders.stages.curate import out_of_frame  # noqa: E402
from egotraj_builders.stages.registration import PRESETS, register_sequence  # noqa: E402
from egotraj_builders.stages.rotation import minimal_bbox, robust_kabsch  # noqa: E402
from egotraj_builders.synthetic.clip_layout import write_clip  # noqa: E402
from egotraj_builders.synthetic.world import TakeConfig, sample_take  # noqa: E402

from egotraj_data import geometry as G  # noqa: E402
from egotraj_data.cli import main  # noqa: E402

CFG = TakeConfig(width=224, height=224)


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("clip")
    write_clip(d, seed=2, config=CFG, progress=False)
    return d


def errors(res, gt):
    ade = np.linalg.norm(res.positions - np.asarray(gt["positions"]), axis=1).mean()
    gd = np.degrees(G.geodesic_angle(G.rotvec_to_matrix(res.rotvecs), G.rotvec_to_matrix(np.asarray(gt["rotvecs"]))))
    cam = np.linalg.norm(res.camera_poses[:, :3, 3] - np.asarray(gt["camera_poses"])[:, :3, 3], axis=1).mean()
    return ade, gd.mean(), cam


def test_robust_kabsch_with_30_percent_outliers(rng):
    src = rng.normal(0, 0.05, (200, 3))
    T = G.se3(G.rpy_to_matrix(np.array([0.3, -0.2, 0.9])), np.array([0.05, -0.02, 0.1]))
    dst = G.transform_points(T, src) + rng.normal(0, 0.0005, (200, 3))
    bad = rng.choice(200, 60, replace=False)
    dst[bad] += rng.normal(0, 0.05, (60, 3))
    fit, inliers = robust_kabsch(src, dst)
    assert np.degrees(G.geodesic_angle(fit[:3, :3], T[:3, :3])) < 0.2
    assert np.linalg.norm(fit[:3, 3] - T[:3, 3]) < 0.002
    assert not inliers[bad].any() or inliers[bad].mean() < 0.1
    plain = G.kabsch(src, dst)[0]
    assert np.degrees(G.geodesic_angle(plain, T[:3, :3])) > 1.0  # outliers do hurt a plain fit


def test_registration_recovers_a_known_camera_motion():
    take = sample_take(3, replace(CFG, head_rot_deg=0.0, head_trans_cm=0.0))
    T_move = G.se3(G.rpy_to_matrix(np.radians([1.0, -1.5, 0.8])), np.array([0.015, -0.01, 0.02]))
    cams = np.stack([take.camera[0], take.camera[0] @ T_move])
    frames = []
    for c in cams:
        items = [(b, take.poses[b.name][0]) for b in take.bodies]
        take._renderer = None
        frames.append(take.render_frame(0) if c is cams[0] else None)
    from egotraj_builders.synthetic.render import Renderer

    r = Renderer(take.K, 224, 224, ss=2)
    frames = [r.render(items, c) for c in cams]
    rgb = np.stack([f.rgb for f in frames])
    depth = np.stack([np.where(f.depth > 0, f.depth, np.nan) for f in frames])
    poses, fit, rmse = register_sequence(rgb, depth, take.K, None, PRESETS["egotraj"])
    assert np.linalg.norm(poses[1][:3, 3] - T_move[:3, 3]) < 0.002
    assert np.degrees(G.geodesic_angle(poses[1][:3, :3], T_move[:3, :3])) < 0.1
    assert fit[1] > 0.8 and rmse[1] < 0.01


def test_extract_given_cameras_and_end_to_end_within_targets(clip_dir):
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    clip = read_clip(clip_dir)
    res = extract(clip, load_config())
    assert res.dropped is None
    ade, gd, cam = errors(res, gt)
    assert ade < 0.015 and gd < 2.0 and cam < 0.01
    assert res.quality["depth_scale"] == "first"  # registered poses share the depth's scale
    clip.camera_poses = np.asarray(gt["camera_poses"])
    res = extract(clip, load_config("egotraj", {"camera": {"backend": "given"}}))
    ade, gd, _ = errors(res, gt)
    assert ade < 0.005 and gd < 2.0
    assert res.init_bbox.shape == (8, 3) and res.points.shape == (8192, 6)
    np.testing.assert_allclose(res.rotvecs[0], 0, atol=1e-9)
    assert np.all(res.quality["track_kept"] <= 1) and res.quality["track_kept"][0] == 1
    assert res.calibration.plane is not None and res.quality["depth_calibrated"].shape == (len(res.positions),)
    assert res.quality["depth_scale"] == "photometric"  # given poses are metric: the plane's distance is measured
    assert abs(res.calibration.photometric["change"]) < 0.003  # exact depth: the measured plane agrees with it


def test_cli_extract_writes_the_contract(clip_dir, tmp_path):
    out = tmp_path / "traj.json"
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    (tmp_path / "poses.json").write_text(json.dumps(gt["camera_poses"]))
    assert main(["extract", str(clip_dir), "--out", str(out), "--camera-poses", str(tmp_path / "poses.json")]) == 0
    doc = json.loads(out.read_text())
    T = len(gt["positions"])
    assert np.shape(doc["positions"]) == (T, 3) and np.shape(doc["quaternions"]) == (T, 4)
    assert np.shape(doc["camera_poses"]) == (T, 4, 4) and np.shape(doc["init_bbox"]) == (8, 3)
    assert len(doc["frames"]) == T and {"reg_fitness", "reg_rmse", "track_kept"} <= set(doc["quality"])
    assert doc["backends"]["camera"] == "given"


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("case,needle", [
    ("intrinsics", "intrinsics.json: missing key(s) ['cy']"),
    ("mask", "mask.png: mask is empty"),
    ("depth_nan", "depth/000000.npy: no valid depth in the first frame"),
    ("frames", "depth: 3 depth frames for"),
    ("corrupt", "rgb/000001.jpg: cannot decode image"),
])
def test_bad_inputs_give_one_line_errors(clip_dir, tmp_path, capsys, case, needle):
    d = _copy(clip_dir, tmp_path / "c")
    if case == "intrinsics":
        k = json.loads((d / "intrinsics.json").read_text())
        del k["cy"]
        (d / "intrinsics.json").write_text(json.dumps(k))
    elif case == "mask":
        cv2.imwrite(str(d / "mask.png"), np.zeros((224, 224), np.uint8))
    elif case == "depth_nan":
        shutil.rmtree(d / "depth")
        (d / "depth").mkdir()
        for i in range(len(list((d / "rgb").glob("*.jpg")))):
            np.save(d / "depth" / f"{i:06d}.npy", np.full((224, 224), np.nan, np.float32))
    elif case == "frames":
        for p in sorted((d / "depth").glob("*.png"))[3:]:
            p.unlink()
    else:
        (d / "rgb" / "000001.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ClipError, match=needle.split(": ", 1)[1].replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]")):
        read_clip(d)
    assert main(["extract", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err


def test_external_tracks_adapter(clip_dir, tmp_path):
    d = _copy(clip_dir, tmp_path / "c")
    gt = json.loads((d / "ground_truth.json").read_text())
    clip = read_clip(d)
    K = clip.K
    pts, valid = G.backproject_depth(clip.depth[0], K)
    P0 = pts[clip.mask & valid][::5]
    M = np.asarray(gt["T_world_object"]) @ np.linalg.inv(np.asarray(gt["T_world_object"])[0])
    Tc = np.asarray(gt["T_world_camera"])
    world0 = G.transform_points(Tc[0], P0)
    cam_t = np.stack([G.transform_points(np.linalg.inv(Tc[t]) @ M[t], world0) for t in range(len(M))])
    np.savez(d / "tracks.npz", tracks=cam_t, visible=np.ones(cam_t.shape[:2], bool))
    res = extract(read_clip(d), load_config("egotraj", {"track": {"backend": "external"}}))
    ade, gd, _ = errors(res, gt)
    assert ade < 0.01 and gd < 2.0


def test_curation_drops_non_rigid_and_out_of_frame(clip_dir, tmp_path):
    clip = read_clip(clip_dir)
    clip.meta["action"] = "C folds the towel on the table."
    clip.meta.pop("object", None)
    res = extract(clip, load_config())
    assert res.dropped.stage == "rigidity" and res.object_name == "towel"
    m = np.zeros((10, 10), bool)
    m[0, 3] = True
    assert out_of_frame(m) and not out_of_frame(np.pad(np.ones((2, 2), bool), 4))


def test_a_step_with_lost_tracks_is_kept_only_where_the_refinement_pins_it():
    from egotraj_builders.stages.curate import check

    cfg = load_config()
    kept = np.array([1.0, 0.8, 0.1, 0.05])  # the tracks are lost from step 2 (a lid flipped open)
    common = dict(is_rigid=True, seg_score=0.9, mask=np.pad(np.ones((4, 4), bool), 4), track_kept=kept,
                  n_points=200, reg_fitness=np.ones(4), cfg=cfg)
    assert check(**common) is not None  # tracks alone: dropped
    assert check(**common, refine_fitness=np.array([1.0, 0.9, 0.8, 0.7])) is None
    drop = check(**common, refine_fitness=np.array([1.0, 0.9, 0.8, 0.2]))
    assert drop.stage == "track" and "step 3" in drop.reason and "fitness 0.20" in drop.reason


def test_config_rejects_unknown_parameters(tmp_path):
    with pytest.raises(TypeError, match="has no parameter"):
        load_config("egotraj", {"track": {"backend": "lk", "params": {"windw": 3}}})
    with pytest.raises(ValueError, match="unknown key 'trak'"):
        load_config("egotraj", {"trak": {"backend": "lk"}})
    from egotraj_data.errors import BackendNotFoundError

    with pytest.raises(BackendNotFoundError, match="Available: external, lk"):
        load_config("egotraj", {"track": {"backend": "spatracker"}})
    for preset in ("paper", "release"):
        assert load_config(preset).camera.params["preset"] == preset


def test_minimal_bbox_contains_the_points(rng):
    pts = rng.normal(size=(300, 3)) * [0.05, 0.02, 0.01]
    box = minimal_bbox(pts)
    assert box.shape == (8, 3)
    extent = np.ptp(box, axis=0)
    assert np.all(extent >= np.ptp(pts, axis=0) * 0.5)
