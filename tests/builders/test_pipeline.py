"""The extraction pipeline on a synthetic clip directory: accuracy against truth, given poses, the CLI."""

from __future__ import annotations

import json
import pickle
import shutil
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")
cv2 = pytest.importorskip("cv2", reason="install egotraj[build]")

from egotraj_builders.clip_dir import read_clip  # noqa: E402
from egotraj_builders.config import load_config  # noqa: E402
from egotraj_builders.pipeline import StageError, extract, object_cloud  # noqa: E402
from egotraj_builders.stages.clouds import off_surface  # noqa: E402
from egotraj_builders.stages.depth import OracleDepth  # noqa: E402
from egotraj_builders.synthetic.clip_layout import write_clip  # noqa: E402
from egotraj_builders.synthetic.world import TakeConfig  # noqa: E402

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


def test_extract_given_cameras_and_end_to_end_within_targets(clip_dir):
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    clip = read_clip(clip_dir)
    res = extract(clip, load_config())
    assert res.dropped is None
    ade, gd, cam = errors(res, gt)
    assert ade < 0.015 and gd < 2.0 and cam < 0.01
    assert res.quality["depth_scale"] == "first"  # registered poses share the depth's scale
    res = extract(replace(clip, T_world_camera=np.asarray(gt["camera_poses"])),
                  load_config("egotraj", {"camera": {"backend": "given"}}))
    ade, gd, _ = errors(res, gt)
    assert ade < 0.005 and gd < 2.0
    assert res.init_bbox.shape == (8, 3) and res.points.shape == (8192, 6)
    np.testing.assert_allclose(res.rotvecs[0], 0, atol=1e-9)
    assert np.all(res.quality["track_kept"] <= 1) and res.quality["track_kept"][0] == 1
    assert res.calibration.plane is not None and res.quality["depth_calibrated"].shape == (len(res.positions),)
    assert res.quality["plane_share"].shape == (len(res.positions),)  # curation's test of an object lying flat
    assert res.quality["plane_share"].max() < 0.5  # seed 2's object stands on the table: its refinement pins it
    assert res.quality["depth_scale"] == "photometric"  # given poses are metric: the plane's distance is measured
    assert abs(res.calibration.photometric["change"]) < 0.003  # exact depth: the measured plane agrees with it
    assert set(res.timings) == {"describe", "rigidity", "localize", "segment", "depth", "track", "camera",
                                "calibrate", "motion"}


def test_trajectory_from_given_object_poses_equals_the_truth(clip_dir):
    """The HOT3D path: camera and object poses given, no tracking; the result is the truth to float error."""
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    clip = replace(read_clip(clip_dir), T_world_camera=np.asarray(gt["T_world_camera"]),
                   T_world_object=np.asarray(gt["T_world_object"]))
    cfg = load_config("egotraj", {"track": "none", "camera": "given", "calibrate": "none", "motion": "given"})
    res = extract(clip, cfg)
    assert res.dropped is None
    np.testing.assert_allclose(res.camera_poses, np.asarray(gt["camera_poses"]), atol=1e-9)
    np.testing.assert_allclose(res.rotvecs, np.asarray(gt["rotvecs"]), atol=1e-7)
    # the centroid is that of the object pixels with depth, the truth's of the visible points: same here
    np.testing.assert_allclose(res.positions, np.asarray(gt["positions"]), atol=2e-4)


def test_a_hole_in_the_first_frames_depth_does_not_move_the_trajectorys_point(clip_dir, monkeypatch):
    """The position is the centroid of the whole mask's surface: pixels without depth take their neighbours'."""
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    clip = replace(read_clip(clip_dir), T_world_camera=np.asarray(gt["T_world_camera"]),
                   T_world_object=np.asarray(gt["T_world_object"]))
    mask = cv2.imread(str(clip_dir / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    ys, xs = np.nonzero(mask)
    hole = mask & (np.arange(mask.shape[1])[None] < np.median(xs))  # the object's left half: no depth
    exact = OracleDepth.estimate

    def holed(self, c):
        d = exact(self, c)
        d[0][hole] = np.nan
        return d

    monkeypatch.setattr(OracleDepth, "estimate", holed)
    cfg = load_config("egotraj", {"track": "none", "camera": "given", "calibrate": "none", "motion": "given"})
    res = extract(clip, cfg)
    c_true = np.asarray(gt["positions"][0])
    seen, _ = object_cloud(clip, holed(OracleDepth(), clip)[0], mask)  # the pixels with depth: the right half
    assert np.linalg.norm(seen.mean(0) - c_true) > 0.01
    assert np.linalg.norm(res.positions[0] - c_true) < 0.002


def test_localisation_cuts_the_clip_and_rebases_the_poses(clip_dir):
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    inst = np.stack([cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                     for p in sorted((clip_dir / "ground_truth" / "instances").glob("*.png"))])
    masks = inst == gt["object_instance_id"]  # per-frame masks, so the cut clip has its first frame's
    clip = replace(read_clip(clip_dir), T_world_camera=np.asarray(gt["camera_poses"]), masks=masks)
    t = clip.times
    cfg = load_config("egotraj", {"camera": "given", "localize": {"backend": "window", "params": {"half_width": 0.3}}})
    res = extract(replace(clip, timestamp=float(t[len(t) // 2])), cfg)
    T = len(res.positions)
    assert T < clip.n_frames and res.clip.frames[0] > 0 and len(res.clip.times) == T
    np.testing.assert_allclose(res.camera_poses[0], np.eye(4), atol=1e-12)
    k = int(res.clip.frames[0])
    P = np.asarray(gt["camera_poses"])
    np.testing.assert_allclose(res.camera_poses, np.linalg.inv(P[k]) @ P[k : k + T], atol=1e-9)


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
    assert doc["backends"]["camera"] == "given" and doc["action"] == gt["text"]
    np.testing.assert_allclose(doc["times"], np.arange(T) / 20.0)


def test_external_tracks_adapter(clip_dir, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(clip_dir, d)
    gt = json.loads((d / "ground_truth.json").read_text())
    clip = read_clip(d)
    pts, valid = G.backproject_depth(clip.depth[0], clip.K)
    P0 = pts[clip.mask & valid][::5]
    M = np.asarray(gt["T_world_object"]) @ np.linalg.inv(np.asarray(gt["T_world_object"])[0])
    Tc = np.asarray(gt["T_world_camera"])
    world0 = G.transform_points(Tc[0], P0)
    cam_t = np.stack([G.transform_points(np.linalg.inv(Tc[t]) @ M[t], world0) for t in range(len(M))])
    np.savez(d / "tracks.npz", tracks=cam_t, visible=np.ones(cam_t.shape[:2], bool))
    res = extract(read_clip(d), load_config("egotraj", {"track": {"backend": "external"}}))
    ade, gd, _ = errors(res, gt)
    assert ade < 0.01 and gd < 2.0


def test_flying_pixels_are_dropped_from_the_first_frame_cloud(clip_dir):
    """The pipeline's cloud leaves out what ``off_surface`` finds, and nothing at exact depth."""
    gt = json.loads((clip_dir / "ground_truth.json").read_text())
    clip = read_clip(clip_dir)
    mask = cv2.imread(str(clip_dir / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    exact = OracleDepth().estimate(clip)[0]
    assert not off_surface(exact, mask).any()  # a surface seen at grazing angles is kept whole
    noisy = OracleDepth(noise_level=0.02, seed=3, family="heldout").estimate(clip)[0]
    off = off_surface(noisy, mask)
    raw, _ = object_cloud(clip, noisy, mask)
    clean, rgb = object_cloud(clip, noisy, mask, flying_rel=0.1)
    assert off.sum() > 5 and len(clean) == len(rgb) == len(raw) - off.sum()
    c_true = np.asarray(gt["positions"][0])  # the visible points' centroid at exact depth
    assert np.linalg.norm(clean.mean(0) - c_true) < np.linalg.norm(raw.mean(0) - c_true)


def test_non_rigid_objects_are_dropped_before_any_image_work(clip_dir):
    clip = replace(read_clip(clip_dir), action="C folds the towel on the table.", object_name=None)
    res = extract(clip, load_config())
    assert res.dropped.stage == "rigidity" and res.object_name == "towel"
    assert "segment" not in res.timings


def test_a_failing_stage_is_named(clip_dir):
    with pytest.raises(StageError, match=r"^camera \(given\): .*needs camera poses") as e:
        extract(read_clip(clip_dir), load_config("egotraj", {"camera": "given"}))
    assert e.value.stage == "camera (given)"
    back = pickle.loads(pickle.dumps(e.value))  # as a process pool returns it: whole, not a BrokenProcessPool
    assert type(back) is StageError and back.stage == e.value.stage and str(back) == str(e.value)


def test_a_can_turned_about_its_axis_is_marked_and_its_turn_taken_from_the_images(tmp_path):
    """A cylinder rotated about its own axis (tuning seed 40): the shape cannot show the turn."""
    gt = write_clip(tmp_path, seed=40, config=TakeConfig(width=160, height=160), fps=10.0, progress=False)
    assert gt["verb"] == "rotate" and gt["category"] == "cylinder" and gt["symmetric"]
    clip = replace(read_clip(tmp_path), T_world_camera=np.asarray(gt["camera_poses"]))
    about = {}
    for twist in ("refinement", "reprojection", "photometric"):
        res = extract(clip, load_config("egotraj", {"camera": "given", "motion": {
            "backend": "tracks", "params": {"symmetric_twist": twist}}}))
        assert res.symmetry.quality == "axis_symmetric"
        axis = np.asarray(gt["symmetry_axis"]) / np.linalg.norm(gt["symmetry_axis"])
        assert np.degrees(np.arccos(abs(res.symmetry.axis @ axis))) < 5
        R_est, R_gt = G.rotvec_to_matrix(res.rotvecs), G.rotvec_to_matrix(np.asarray(gt["rotvecs"]))
        err = G.geodesic_angle(R_est, R_gt)
        about[twist] = np.degrees(err[-1])
    assert about["reprojection"] < about["refinement"] - 5, about
    assert about["photometric"] < min(about["reprojection"], about["refinement"] - 5), about  # 65, 82, 99 degrees


def test_a_symmetry_the_motion_refutes_is_not_marked(tmp_path, monkeypatch):
    """The sample says 'ok', not 'axis_symmetric', where the motion stage found the shape no surface of revolution."""
    from egotraj_builders.stages import given_poses

    gt = write_clip(tmp_path, seed=40, config=TakeConfig(width=160, height=160), fps=10.0, progress=False)
    clip = replace(read_clip(tmp_path), T_world_camera=np.asarray(gt["T_world_camera"]),
                   T_world_object=np.asarray(gt["T_world_object"])).select(np.arange(4))
    cfg = load_config("egotraj", {"track": "none", "camera": "given", "motion": "given"})
    assert extract(clip, cfg).symmetry.quality == "axis_symmetric"
    fit = given_poses.GivenObjectPoses.fit
    monkeypatch.setattr(given_poses.GivenObjectPoses, "fit", lambda self, c, x: replace(fit(self, c, x), refuted=True))
    res = extract(clip, cfg)
    assert res.symmetry.quality == "ok" and not res.symmetry.axis.any()


def test_the_lead_in_makes_the_objects_depth_metric_with_given_cameras(tmp_path):
    gt = write_clip(tmp_path, seed=2, config=CFG, lead_in_s=1.0, progress=False)
    clip = read_clip(tmp_path)
    n = clip.lead_in.n_frames
    assert n == len(gt["lead_in_frames"]) >= 16 and clip.n_frames == len(gt["positions"])
    inst = np.stack([cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                     for p in sorted((tmp_path / "ground_truth" / "instances").glob("*.png"))])[n:]
    on_object = inst == gt["object_instance_id"]
    depth = np.where(on_object, clip.depth * 1.03, clip.depth)  # 3 % too far on the object, right on the table
    clip = replace(clip, depth=depth, T_world_camera=np.asarray(gt["camera_poses"]),
                   lead_in=replace(clip.lead_in, T_world_camera=np.asarray(gt["lead_in_camera_poses"])))
    res = extract(clip.select(np.arange(6)), load_config("egotraj", {"camera": "given"}))
    c0 = np.asarray(gt["positions"][0])
    assert np.linalg.norm(res.positions[0] - c0) < 0.3 * 0.03 * c0[2]  # the table cannot show the object's own error
    assert abs(res.quality["object_scale"]["scale"] * 1.03 - 1) < 0.01, res.quality["object_scale"]
    off = load_config("egotraj", {"camera": "given", "calibrate": {"backend": "plane", "params": {"lead_in_scale": False}}})
    assert "object_scale" not in extract(clip.select(np.arange(3)), off).quality


def test_the_centroid_takes_the_lead_ins_depth_where_frame_0_has_none(tmp_path):
    """A hole in frame 0's depth over the object is filled with the lead-in's depth there, not its edge's."""
    gt = write_clip(tmp_path, seed=2, config=CFG, lead_in_s=0.5, progress=False)
    clip = read_clip(tmp_path)
    inst = cv2.imread(str(sorted((tmp_path / "ground_truth" / "instances").glob("*.png"))[clip.lead_in.n_frames]),
                      cv2.IMREAD_UNCHANGED)
    v, u = np.nonzero(inst == gt["object_instance_id"])
    depth = clip.depth.copy()
    depth[0, v[u < np.median(u)], u[u < np.median(u)]] = np.nan  # half of the object without depth in frame 0
    clip = replace(clip, depth=depth, T_world_camera=np.asarray(gt["camera_poses"]),
                   lead_in=replace(clip.lead_in, T_world_camera=np.asarray(gt["lead_in_camera_poses"])))

    def first_error(**over):  # exact depth, kept as it is: half an object is too little for its own scale
        res = extract(clip.select(np.arange(3)), load_config("egotraj", {"camera": "given", "calibrate": "none", **over}))
        return np.linalg.norm(res.positions[0] - np.asarray(gt["positions"][0]))

    filled, edge = first_error(), first_error(centroid_lead_in=False)
    assert filled < 0.001 and edge > 3 * filled, (filled, edge)
    assert first_error(camera="registration") > 3 * filled  # no metric poses: no lead-in depth


def test_the_symmetry_mark_reads_the_depth_fused_over_the_lead_in(tmp_path, monkeypatch):
    """With metric cameras and a lead-in, the mark's cloud is frame 0's object fused at rest, in the cloud's scale."""
    import egotraj_builders.pipeline as pipeline

    gt = write_clip(tmp_path, seed=2, config=CFG, lead_in_s=0.5, progress=False)
    clip = read_clip(tmp_path)
    n = clip.lead_in.n_frames
    inst = np.stack([cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                     for p in sorted((tmp_path / "ground_truth" / "instances").glob("*.png"))])
    far = np.where(inst == gt["object_instance_id"], 1.03, 1.0)  # the object 3 % too far: the lead-in corrects it
    clip = replace(clip, depth=clip.depth * far[n:], T_world_camera=np.asarray(gt["camera_poses"]),
                   lead_in=replace(clip.lead_in, depth=clip.lead_in.depth * far[:n],
                                   T_world_camera=np.asarray(gt["lead_in_camera_poses"])))
    seen, test, inputs, given = [], pipeline._symmetry, [], pipeline.MotionInputs
    monkeypatch.setattr(pipeline, "_symmetry", lambda plane, rough, pts0, contact, rest=None: (
        seen.append((pts0, rest, rough)) or test(plane, rough, pts0, contact, rest)))
    monkeypatch.setattr(pipeline, "MotionInputs", lambda *a: inputs.append(given(*a)) or inputs[-1])
    res = extract(clip.select(np.arange(3)), load_config("egotraj", {"camera": "given"}))
    assert abs(res.quality["object_scale"]["scale"] * 1.03 - 1) < 0.01
    pts0, rest, rough = seen[-1]
    assert 0 <= rough < 0.01 and inputs[-1].depth_roughness == rough  # the mark's and the motion's: one figure
    assert rest is not None and abs(len(rest) - len(pts0)) < 0.05 * len(pts0)
    shift = np.linalg.norm(np.median(rest, 0) - np.median(pts0, 0))
    assert shift < 0.001, shift  # in the calibrated scale (1.5 cm off in the estimate's own)
    for off in ({"symmetry_lead_in": False}, {"camera": "registration"}):  # turned off; no metric poses
        extract(clip.select(np.arange(3)), load_config("egotraj", {"camera": "given", **off}))
        assert seen[-1][1] is None
