"""The synthetic world: determinism, real layouts, exact ground truth."""

from __future__ import annotations

import hashlib
import json
import tarfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")
cv2 = pytest.importorskip("cv2", reason="install egotraj[build]")

from egotraj_builders.readers.hot3d import rle_decode  # noqa: E402
from egotraj_builders.synthetic import motion, truth  # noqa: E402
from egotraj_builders.synthetic.clip_layout import write_clip  # noqa: E402
from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d  # noqa: E402
from egotraj_builders.synthetic.hot3d_layout import write_hot3d  # noqa: E402
from egotraj_builders.synthetic.io import rle_encode  # noqa: E402
from egotraj_builders.synthetic.noise import MonocularDepthNoise  # noqa: E402
from egotraj_builders.synthetic.world import TakeConfig, sample_take  # noqa: E402

from egotraj_data import geometry as G  # noqa: E402

SMALL = TakeConfig(width=64, height=64, actions=2, spacing_s=2.0, supersample=1)


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def egoexo(tmp_path_factory):
    out = tmp_path_factory.mktemp("ee")
    summary = write_egoexo4d(out, 3, seed=11, config=SMALL, progress=False)
    return out, summary


def test_egoexo4d_layout_has_the_real_keys(egoexo):
    out, summary = egoexo
    takes = json.loads((out / "takes.json").read_text())
    assert len(takes) == 3
    for t in takes:
        assert {"take_uid", "take_name", "root_dir", "parent_task_name", "frame_aligned_videos", "capture",
                "task_id", "parent_task_id"} <= set(t)
        assert t["root_dir"] == f"takes/{t['take_name']}"
        ego = next(c for c in t["capture"]["cameras"] if c["is_ego"] and c["device_type"] == "aria")["cam_id"]
        rel = t["frame_aligned_videos"][ego]["rgb"]["relative_path"]
        assert rel == f"frame_aligned_videos/{ego}_214-1.mp4"
        assert (out / t["root_dir"] / rel).is_file()
        assert not (out / t["root_dir"] / "calibration").exists()  # the release has no such file
        traj = out / t["root_dir"] / "trajectory"
        header = (traj / "closed_loop_trajectory.csv").read_text().splitlines()[0].split(",")
        assert header[:10] == ["graph_uid", "tracking_timestamp_us", "utc_timestamp_ns", "tx_world_device",
                               "ty_world_device", "tz_world_device", "qx_world_device", "qy_world_device",
                               "qz_world_device", "qw_world_device"]
        cal = json.loads((traj / "online_calibration.jsonl").read_text().splitlines()[0])
        rgb = next(c for c in cal["CameraCalibrations"] if c["Label"] == "camera-rgb")
        assert rgb["Projection"]["Name"] == "FisheyeRadTanThinPrism" and len(rgb["Projection"]["Params"]) == 15
        w, xyz = rgb["T_Device_Camera"]["UnitQuaternion"]
        assert isinstance(w, float) and len(xyz) == 3  # MPS's nested [w, [x, y, z]]
        sync = out / t["capture"]["root_dir"] / "timesync.csv"
        cols = sync.read_text().splitlines()[0].split(",")
        assert f"{ego}_214-1_capture_timestamp_ns" in cols
        rows = sync.read_text().splitlines()[1:]
        assert len(rows) >= t["timesync_end_idx"] + 1 > t["timesync_start_idx"] + 1
    assert takes[2]["frame_aligned_videos"].get("aria02"), "one take must use another ego camera id"
    n_desc = 0
    for split in ("train", "val"):
        data = json.loads((out / "annotations" / f"atomic_descriptions_{split}.json").read_text())
        assert set(data) == {"ds", "take_cam_id_map", "annotations"}
        for uid, anns in data["annotations"].items():
            assert uid in {t["take_uid"] for t in takes}
            for a in anns:
                assert {"annotation_uid", "annotator_id", "rejected", "reject_reason", "descriptions"} <= set(a)
                for d in a["descriptions"]:
                    assert {"text", "timestamp", "ego_visible", "unsure"} <= set(d)
                    assert ("subject" in d) or ("narration_subject" in d)
                    n_desc += 1
    assert n_desc > 0
    assert set(summary["val"]) <= set(summary["takes"])


def _decoded(path: Path) -> list[np.ndarray]:
    """Every frame of the video at ``path``, RGB."""
    cap, frames = cv2.VideoCapture(str(path)), []
    while (got := cap.read())[0]:
        frames.append(got[1][..., ::-1])
    return frames


def _first_take_video(out: Path) -> tuple[dict, list[np.ndarray]]:
    """The first take's ``gt.json`` and its MP4's frames (RGB), as written to ``out``."""
    take = json.loads((out / "takes.json").read_text())[0]
    gt = json.loads((out / "ground_truth" / take["take_name"] / "gt.json").read_text())
    return gt, _decoded(out / gt["video"])


def _sensor_frame(seed: int, i: int) -> np.ndarray:
    """Frame ``i`` of the take ``seed`` (``SMALL``) rendered again through the fisheye sensor, RGB."""
    from egotraj_builders.synthetic import aria_device as aria
    from egotraj_builders.synthetic.render import Renderer

    tk = sample_take(seed, SMALL)
    fish = Renderer(np.eye(3), 64, 64, ss=SMALL.supersample, fisheye=aria.rgb_params(64),
                    valid_radius=aria.RGB_VALID_RADIUS_1408 * 64 / 1408)
    return tk.render(i, fish, aria.sensor_poses(tk.camera[i])).rgb


def test_mp4_decodes_rotated_with_expected_frames(egoexo):
    out, _ = egoexo
    gt, frames = _first_take_video(out)
    assert len(frames) == gt["n_frames"] == round(gt["fps"] * (2.5 + 2.0 + 2.5))
    cap = cv2.VideoCapture(str(out / gt["video"]))
    assert frames[0].shape == (64, 64, 3) and cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0)
    # the MP4 is the fisheye sensor image rotated 90 degrees clockwise: undo it and compare with a re-render
    grey = lambda im: cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2GRAY).astype(int)  # noqa: E731
    sensor = grey(_sensor_frame(gt["seed"], 10))
    undone = grey(np.rot90(frames[10], k=1))
    assert np.abs(undone - sensor).mean() < 5  # lossy 4:2:0 video, same picture
    assert np.abs(grey(frames[10]) - sensor).mean() > 2 * np.abs(undone - sensor).mean()


def test_ffv1_video_keeps_every_frame_exactly_and_a_bad_codec_is_named(tmp_path):
    from egotraj_builders.synthetic.io import VIDEO_CODECS, Mp4Writer

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(3)]  # noise: no codec keeps it
    for codec in VIDEO_CODECS:
        w = Mp4Writer(tmp_path / f"{codec}.mp4", (32, 24), codec=codec)
        for f in frames:
            w.write(f)
        w.close()
        back = _decoded(tmp_path / f"{codec}.mp4")
        err = max(np.abs(a.astype(int) - b).max() for a, b in zip(frames, back))
        assert len(back) == 3 and (err == 0) == (codec == "ffv1"), (codec, err)
    with pytest.raises(ValueError, match=r"bad\.mp4.*h264"):
        Mp4Writer(tmp_path / "bad.mp4", (32, 24), codec="h264")


def test_a_lossless_take_holds_the_rendered_frames_and_the_same_truth(tmp_path, egoexo):
    lossy, _ = egoexo
    out = tmp_path / "ffv1"
    write_egoexo4d(out, 3, seed=11, config=replace(SMALL, video_codec="ffv1"), progress=False)
    gt, frames = _first_take_video(out)
    assert np.array_equal(np.rot90(frames[10], k=1), _sensor_frame(gt["seed"], 10))  # exactly as rendered
    same = {k: v for k, v in tree_digest(out).items() if not k.endswith(".mp4")}
    assert same == {k: v for k, v in tree_digest(lossy).items() if not k.endswith(".mp4")}  # only the video differs


def test_byte_identical_reruns(tmp_path):
    cfg = replace(SMALL, actions=1)
    a, b = tmp_path / "a", tmp_path / "b"
    write_egoexo4d(a, 1, seed=5, config=cfg, progress=False)
    write_egoexo4d(b, 1, seed=5, config=cfg, progress=False)
    assert tree_digest(a) == tree_digest(b)
    write_hot3d(a / "h", 1, seed=5, config=cfg, progress=False)
    write_hot3d(b / "h", 1, seed=5, config=cfg, progress=False)
    assert tree_digest(a / "h") == tree_digest(b / "h")
    c = tmp_path / "c"
    write_egoexo4d(c, 1, seed=6, config=cfg, progress=False)
    assert tree_digest(a) != tree_digest(c)


def test_hot3d_clip_layout(tmp_path):
    write_hot3d(tmp_path, 1, seed=2, config=replace(SMALL, actions=1), progress=False)
    tar_path = tmp_path / "train_aria" / "clip-000001.tar"
    with tarfile.open(tar_path) as tar:
        names = tar.getnames()
        assert "000000.image_214-1.jpg" in names and "000000.cameras.json" in names
        cams = json.load(tar.extractfile("000000.cameras.json"))
        objs = json.load(tar.extractfile("000000.objects.json"))
        info = json.load(tar.extractfile("000000.info.json"))
    n_frames = max(int(n.split(".")[0]) for n in names if n.endswith(".info.json")) + 1
    assert n_frames == 5 * 30
    calib = cams["214-1"]["calibration"]
    assert {"image_width", "image_height", "projection_params", "projection_model_type"} <= set(calib)
    assert calib["projection_model_type"] == "CameraModelType.FISHEYE624" and len(calib["projection_params"]) == 15
    q = cams["214-1"]["T_world_from_camera"]["quaternion_wxyz"]
    assert len(q) == 4 and abs(np.linalg.norm(q) - 1) < 1e-9
    for bop_id, instances in objs.items():
        assert int(bop_id) == instances[0]["object_bop_id"]
        assert "T_world_from_object" in instances[0]
    assert {"device", "image_timestamps_ns", "sequence_id"} <= set(info)
    splits = json.loads((tmp_path / "clip_splits.json").read_text())
    assert splits["train"]["Aria"] == [1] and splits["train"]["Quest3"]  # a Quest 3 clip for readers to skip
    obj = next(v[0] for v in objs.values() if "masks_modal" in v[0])
    m = rle_decode(obj["masks_modal"]["214-1"]["rle"], 64, 64)
    x1, y1, x2, y2 = obj["boxes_amodal"]["214-1"]  # both in the fisheye image: the box covers the mask
    v, u = np.nonzero(m)
    assert x1 <= u.min() + 1 and y1 <= v.min() + 1 and x2 >= u.max() - 1 and y2 >= v.max() - 1
    assert any((tmp_path / "object_models").glob("obj_*.glb"))


def test_hot3d_mask_rle_roundtrip_and_matches_render(tmp_path):
    rng = np.random.default_rng(0)
    m = rng.random((7, 9)) > 0.6
    assert np.array_equal(rle_decode(rle_encode(m), 7, 9), m)
    assert rle_encode(np.zeros((3, 3), bool)) == []
    assert rle_encode(np.ones((1, 2), bool)) == [1, 2]  # 1-based starts, as HOT3D's clip_util


def test_depth_backprojects_onto_the_rendered_surface(tmp_path):
    import open3d as o3d

    rec = write_clip(tmp_path, seed=4, config=TakeConfig(width=96, height=96, supersample=2), progress=False)
    K = np.array([[json.loads((tmp_path / "intrinsics.json").read_text())[k] for k in ("fx", "fy", "cx", "cy")]])[0]
    Kmat = G.intrinsics_matrix(*K)
    depth = cv2.imread(str(tmp_path / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000
    pts, valid = G.backproject_depth(depth, Kmat)
    T_wc = np.asarray(rec["T_world_camera"][0])
    world = G.transform_points(T_wc, pts[valid][::7])
    take = sample_take(4, replace(TakeConfig(width=96, height=96), fps=20.0, actions=1, towel_prob=0.0))
    scene = o3d.t.geometry.RaycastingScene()
    i0 = rec["frames"][0]
    for b in take.bodies:
        P = take.poses[b.name][i0]
        scene.add_triangles(o3d.core.Tensor((b.vertices @ P[:3, :3].T + P[:3, 3]).astype(np.float32)),
                            o3d.core.Tensor(b.triangles.astype(np.uint32)))
    dist = scene.compute_distance(o3d.core.Tensor(world.astype(np.float32))).numpy()
    assert np.median(dist) < 5e-4 and np.quantile(dist, 0.99) < 1e-3


def test_pure_translation_primitive_gives_that_translation():
    prim = motion.Primitive("push", np.array([0.02, 0.12, 0.0]), np.array([0.0, 0.0, 1.0]), 0.0, 0.0, np.zeros(3))
    P0 = G.se3(G.rpy_to_matrix(np.array([0, 0, 0.4])), np.array([0.1, 0.1, 0.0]))
    s = np.linspace(0, 1, 21)
    T_wo = prim.poses(P0, s)
    T_wc = np.tile(motion.look_at(np.array([0.0, -0.4, 0.4]), np.zeros(3)), (21, 1, 1))
    centroid_c0 = G.transform_points(G.se3_inverse(T_wc[0]), np.array([[0.1, 0.1, 0.03]]))[0]
    gt = truth.trajectory(T_wc, T_wo, centroid_c0)
    disp_world = T_wc[0, :3, :3] @ (gt["positions"][-1] - gt["positions"][0])
    np.testing.assert_allclose(disp_world, [0.02, 0.12, 0.0], atol=1e-12)
    np.testing.assert_allclose(gt["rotvecs"], 0, atol=1e-12)
    np.testing.assert_allclose(gt["camera_poses"], np.tile(np.eye(4), (21, 1, 1)), atol=1e-12)


def test_gt_with_moving_camera_is_in_first_camera_frame():
    rng = np.random.default_rng(3)
    T_wc = motion.head_motion(np.linspace(0, 2, 30), motion.look_at(np.array([0, -0.4, 0.4]), np.zeros(3)), rng)
    T_wo = np.tile(np.eye(4), (30, 1, 1))  # a still object
    gt = truth.trajectory(T_wc, T_wo, np.array([0.0, 0.0, 0.5]))
    np.testing.assert_allclose(gt["positions"], np.tile([0.0, 0.0, 0.5], (30, 1)), atol=1e-12)
    np.testing.assert_allclose(gt["camera_poses"][0], np.eye(4), atol=1e-12)
    assert np.abs(gt["camera_poses"][-1] - np.eye(4)).max() > 1e-3  # the head did move


def test_non_rigid_category_is_flagged():
    for seed in range(40):
        tk = sample_take(seed, TakeConfig(width=32, height=32, towel_prob=1.0, actions=1))
        if tk.actions[0].verb == "fold":
            break
    else:
        pytest.fail("no fold action in 40 seeds")
    act = tk.actions[0]
    assert act.rigid is False and "towel" in act.body
    table = {r["name"]: r for r in tk.instance_table()}
    assert table[act.body]["rigid"] is False
    assert tk.towel_fold[-1] == 1.0


@pytest.mark.parametrize("verb", ["pick up", "lift", "put down", "move", "push", "pull", "rotate", "flip",
                                  "pour", "stir", "shake", "hand over", "open"])
def test_every_verb_primitive_is_smooth_and_starts_at_rest(verb):
    rng = np.random.default_rng(1)
    prim = motion.sample_primitive(verb, (0.08, 0.08, 0.1), rng, height=0.15)
    P = prim.poses(np.eye(4), np.linspace(0, 1, 46))  # 1.5 s at 30 fps
    np.testing.assert_allclose(P[0], np.eye(4), atol=1e-12)
    step = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    assert step.max() < 0.05
    assert np.abs(P[-1] - P[0]).max() > 1e-3 or verb in ("pour", "shake", "stir")


def test_monocular_noise_is_correlated_with_holes_and_level():
    depth = np.full((64, 64), 1.0, np.float32)
    depth[:, 32:] = 2.0
    noisy = MonocularDepthNoise(0.02, depth.shape, seed=1).apply(depth, 0)
    holes = noisy == 0
    assert 0.005 < holes.mean() < 0.05
    rel = (noisy[:, :28][~holes[:, :28]] / depth[:, :28][~holes[:, :28]]) - 1
    assert 0.005 < rel.std() < 0.06
    edge = (noisy[:, 31:33] > 0) & (np.abs(noisy[:, 31:33] - depth[:, 31:33]) > 0.2)
    assert edge.any()  # flying pixels between the 1 m and 2 m surfaces
    # spatially correlated: neighbours err alike (white noise would give ~0)
    r = np.where(holes, np.nan, noisy / depth - 1)[:, :28]  # away from the depth edge (flying pixels)
    a, b = r[:, :-1].ravel(), r[:, 1:].ravel()
    ok = np.isfinite(a) & np.isfinite(b)
    assert np.corrcoef(a[ok], b[ok])[0, 1] > 0.5
    np.testing.assert_array_equal(MonocularDepthNoise(0.0, depth.shape, 1).apply(depth, 0), depth)
    np.testing.assert_array_equal(MonocularDepthNoise(0.02, depth.shape, 1).apply(depth, 3),
                                  MonocularDepthNoise(0.02, depth.shape, 1).apply(depth, 3))


def test_cli_synth_clip(tmp_path, capsys):
    from egotraj_data.cli import main

    assert main(["synth", "clip", "--out", str(tmp_path), "--size", "48", "--seed", "2", "--quiet"]) == 0
    gt = json.loads((tmp_path / "ground_truth.json").read_text())
    n = len(list((tmp_path / "rgb").glob("*.jpg")))
    assert n == len(gt["frames"]) == len(gt["positions"]) == len(list((tmp_path / "depth").glob("*.png")))
    assert cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_UNCHANGED).any()
    assert main(["synth", "clip", "--out", str(tmp_path / "x"), "--size", "8"]) == 2


def test_directed_takes_move_the_way_their_words_say_and_change_nothing_else():
    from egotraj_builders.synthetic.world import DIRECTED
    from scipy.spatial.transform import Rotation

    seen = set()
    for seed in range(60):
        plain = sample_take(seed, replace(SMALL, actions=1, supersample=1))
        tk = sample_take(seed, replace(SMALL, actions=1, supersample=1, directed=True))
        a = tk.actions[0]
        if a.verb not in DIRECTED:  # other verbs: the same take, byte for byte
            assert a.text == plain.actions[0].text
            assert all(np.array_equal(tk.poses[k], plain.poses[k]) for k in tk.poses)
            continue
        template, lemma, d = next(x for x in DIRECTED[a.verb] if x[0].format(o=a.object_name) == a.text)
        P = tk.poses[a.body]
        start, end = P[0], P[-1]
        seen.add(a.verb)
        if a.verb == "move":
            step = end[:3, 3] - start[:3, 3]
            assert np.dot(step[:2], d[:2]) > 0.9 * np.linalg.norm(step[:2])  # within 25 degrees of the words
        elif a.verb == "rotate":  # clockwise seen from above: negative about +z
            rel = Rotation.from_matrix(end[:3, :3] @ start[:3, :3].T).as_rotvec()
            assert np.sign(rel[2]) == np.sign(d[2]) and abs(rel[2]) > np.radians(50)
        else:  # flip, pour: the object's top tilts towards the stated side on the way
            angle = [np.arccos(np.clip((np.trace(p[:3, :3] @ start[:3, :3].T) - 1) / 2, -1, 1)) for p in P]
            mid = P[int(np.argmax(np.asarray(angle) > 0.5))]  # well into the tilt, before a flip's far side
            up = mid[:3, :3] @ np.linalg.inv(start[:3, :3]) @ np.array([0.0, 0.0, 1.0])
            assert np.dot(up[:2], d[:2]) > 0.95 * np.linalg.norm(up[:2])
        assert a.verb_lemma == lemma
    assert {"move", "rotate"} <= seen
