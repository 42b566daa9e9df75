"""The per-step consistency test between the 2D tracks and the refinement against the first frame."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("open3d")

from egotraj_builders.stages.motion import MotionInputs, TrackedMotion
from egotraj_builders.stages.track import Tracks
from egotraj_builders.stages.turn_seen import SeenTurn
from egotraj_builders.stages.twist import reprojection_px
from scipy.spatial.transform import Rotation

from egotraj_data.geometry import se3, transform_points

K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])


def _turn(deg: float, centre: np.ndarray) -> np.ndarray:
    """A turn by ``deg`` about the camera's y axis through ``centre`` (a can standing upright, seen level)."""
    R = Rotation.from_euler("y", deg, degrees=True).as_matrix()
    return se3(R, centre - R @ centre)


def _scene(T: int = 6, step_deg: float = 8.0):
    rng = np.random.default_rng(0)
    centre = np.array([0.0, 0.0, 0.5])
    a = rng.uniform(-1.2, 1.2, 200)
    X0 = centre + np.stack([0.04 * np.sin(a), rng.uniform(-0.05, 0.05, 200), -0.04 * np.cos(a)], 1)
    truth = np.stack([_turn(step_deg * t, centre) for t in range(T)])
    uv = np.stack([(transform_points(M, X0) @ K.T)[:, :2] / (transform_points(M, X0) @ K.T)[:, 2:] for M in truth])
    xyz = np.stack([transform_points(M, X0) for M in truth])
    tracks = Tracks(uv=uv, visible=np.ones((T, 200), bool), xyz=xyz)
    x = MotionInputs(mask=None, depth=np.ones((T, 240, 320)), tracks=tracks, poses=np.tile(np.eye(4), (T, 1, 1)),
                     dynamic=None, points=X0, colors=np.full((200, 3), 0.5))
    return SimpleNamespace(K=K), x, xyz, truth


def test_a_refinement_that_slides_about_the_axis_is_refused():
    clip, x, xyz, truth = _scene()
    ok = np.ones(xyz.shape[:2], bool)

    def slid(self, clip, x, source, init, t):  # colored ICP's pull back towards the first frame's turn
        return truth[t] @ np.linalg.inv(_turn(8.0 * t, np.array([0, 0, 0.5]))), 0.95, 0.001, np.zeros((0, 3))

    for px, want in ((None, "slid"), (2.0, "tracks")):
        m = TrackedMotion(consistency_px=px)
        m._refine = slid.__get__(m)
        M, q = m.fit_steps(clip, x, xyz, ok, source=None)
        angle = np.degrees(Rotation.from_matrix(M[-1, :3, :3] @ truth[-1, :3, :3].T).magnitude())
        if want == "slid":
            assert angle > 15 and q["inconsistent"].sum() == 0 and q["reproj_px"][-1] > 5
        else:
            assert angle < 0.1 and q["inconsistent"][1:].all() and q["reproj_px"][-1] < 0.1


@pytest.mark.parametrize("roughness, margin", [(0.0, 0.01), (0.002, 0.01), (0.02, 0.06), (float("nan"), 0.03)])
def test_the_pixels_fits_take_as_hidden_what_lies_in_front_by_more_than_the_depths_error(roughness, margin):
    """The occluder margin of every step's pixel fits follows the depth's roughness beside the object."""
    clip, x, xyz, truth = _scene()
    seen = []

    def refine(self, clip, x, source, init, t):
        return truth[t], 0.95, 0.001, np.zeros((0, 3))

    def twist(self, clip, x, M, *a, **k):
        seen.append(a[-3].occlusion)  # the step's ``look``
        return M

    m = TrackedMotion(occlusion=(0.01, 3.0, 0.03))
    m._refine, m._twist = refine.__get__(m), twist.__get__(m)
    m.fit_steps(clip, replace(x, depth_roughness=roughness), xyz, np.ones(xyz.shape[:2], bool), source=None)
    assert np.allclose(seen, margin) and len(seen) == len(truth) - 1


def test_a_refinement_that_agrees_with_the_tracks_is_kept():
    clip, x, xyz, truth = _scene()
    ok = np.ones(xyz.shape[:2], bool)
    nudge = _turn(0.2, np.array([0, 0, 0.5]))  # a small correction the tracks do not contradict

    m = TrackedMotion(consistency_px=2.0)
    m._refine = (lambda self, clip, x, source, init, t: (nudge @ truth[t], 0.95, 0.001, np.zeros((0, 3)))).__get__(m)
    M, q = m.fit_steps(clip, x, xyz, ok, source=None)
    assert q["inconsistent"].sum() == 0 and q["refined"].all()
    np.testing.assert_allclose(M[-1], nudge @ truth[-1], atol=1e-9)
    assert np.isnan(reprojection_px(np.eye(4), xyz[0], x.tracks.uv[1], np.zeros(200, bool), K, np.eye(4)))


def test_keep_twist_takes_the_turn_about_the_axis_from_the_tracks():
    from egotraj_builders.stages.symmetry import Symmetry
    from egotraj_builders.stages.twist import keep_twist

    c = np.array([0.02, -0.01, 0.5])
    axis = np.array([0.0, -0.8, -0.6])  # a can's axis, tilted towards the camera
    twist = se3(Rotation.from_rotvec(np.radians(40) * axis).as_matrix(), np.zeros(3))
    twist[:3, 3] = c - twist[:3, :3] @ c
    init = twist  # the tracks saw a 40 degree turn about the axis
    swing = se3(Rotation.from_rotvec(np.radians(1.5) * np.array([1.0, 0, 0])).as_matrix(), np.zeros(3))
    swing[:3, 3] = c - swing[:3, :3] @ c + [0.003, 0, 0]  # and a 1.5 degree tilt plus 3 mm the shape fixes
    refined = swing @ np.linalg.inv(twist) @ init  # colored ICP undid the turn (its geometry cannot see it)
    out = keep_twist(refined, init, Symmetry("axis_symmetric", axis, 0.01, c))
    np.testing.assert_allclose(out, swing @ init, atol=1e-9)
    # a sphere: the refinement's displacement of the centre only, the rotation all from the tracks
    out = keep_twist(refined, init, Symmetry("spherical", np.zeros(3), 0.01, c))
    np.testing.assert_allclose(out[:3, :3], init[:3, :3], atol=1e-9)
    np.testing.assert_allclose(out[:3, :3] @ c + out[:3, 3], refined[:3, :3] @ c + refined[:3, 3], atol=1e-9)


def test_twist_by_reprojection_recovers_a_turn_the_shape_cannot_show():
    from egotraj_builders.stages.symmetry import Symmetry
    from egotraj_builders.stages.twist import twist_by_reprojection

    clip, x, xyz, truth = _scene(T=6, step_deg=8.0)
    sym = Symmetry("axis_symmetric", np.array([0.0, 1.0, 0.0]), 0.01, np.array([0.0, 0.0, 0.5]))
    sel = np.ones(200, bool)
    for t in (1, 5):  # the refinement left the can unturned; the tracks say 8 and 40 degrees
        out = twist_by_reprojection(np.eye(4), xyz[0], x.tracks.uv[t], sel, K, np.eye(4), sym)
        np.testing.assert_allclose(out, truth[t], atol=1e-5)
    # without enough tracks, or when the turn explains nothing, the pose is left as it is
    assert np.array_equal(twist_by_reprojection(np.eye(4), xyz[0], x.tracks.uv[5], sel & (np.arange(200) < 5), K,
                                                np.eye(4), sym), np.eye(4))
    assert np.allclose(twist_by_reprojection(truth[5], xyz[0], x.tracks.uv[5], sel, K, np.eye(4), sym), truth[5])


def _box_frames(truth: np.ndarray):
    """Frames 0 and 1 (rgb, depth, object mask) of a textured box on a wall, moved by ``truth`` between them."""
    from egotraj_builders.synthetic.render import Body, Renderer, Texture
    from egotraj_builders.synthetic.shapes import _box

    rng = np.random.default_rng(7)
    box = Body.from_mesh("box", 1, _box(0.10, 0.06, 0.04), Texture.random(rng, (10, 25)))
    wall = Body.from_mesh("wall", 2, _box(2.0, 2.0, 0.01), Texture.random(rng, (3, 6)))
    T0 = se3(Rotation.from_euler("xy", [-60, 20], degrees=True).as_matrix(), [0.0, 0.02, 0.45])
    wall_pose = se3(np.eye(3), [0.0, 0.0, 0.9])
    r = Renderer(K, 320, 240, ss=1)
    out = []
    for T in (T0, truth @ T0):
        f = r.render([(box, T), (wall, wall_pose)], np.eye(4))
        out.append((f.rgb, np.where(f.depth > 0, f.depth, np.nan), f.instance == 1))
    return out


def test_the_refinement_weighs_colour_little_since_a_turned_face_is_shaded_otherwise(monkeypatch):
    """A textured box turned 40° under the renderer's light: its faces' shading changes, and colour pulls the fit."""
    from egotraj_builders.stages import motion
    from egotraj_builders.stages.clouds import make_cloud
    from egotraj_builders.stages.refinement import refine_step

    from egotraj_data.geometry import backproject_depth

    centre = np.array([0.0, 0.02, 0.45])
    truth = se3(np.eye(3), [0.005, 0.0, 0.0]) @ _turn(40.0, centre)
    (f0, f1) = _box_frames(truth)
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    source = make_cloud(pts[valid & f0[2]], f0[0][valid & f0[2]] / 255.0, voxel=0.003, normal_radius=0.03)

    def err(lam: float) -> float:
        M = refine_step(source, _turn(2.0, centre) @ truth, K, f1[0], f1[1], np.eye(4), max_dist=0.01,
                        lambda_geometric=lam, margin_px=15)[0]
        return float(np.degrees(Rotation.from_matrix(M[:3, :3] @ truth[:3, :3].T).magnitude()))

    weights = TrackedMotion().refine_lambda
    assert err(weights[0]) < 0.6 * err(0.968) and err(0.968) > 0.5  # Open3D's default weight
    assert err(1.0) < 0.1  # geometry alone: the box's faces pin it
    seen = []  # a sphere keeps the second weight: colour alone holds its rotation
    monkeypatch.setattr(motion, "refine_step", lambda *a, **kw: seen.append(kw["lambda_geometric"]))
    for quality in ("ok", "axis_symmetric", "spherical"):
        x = SimpleNamespace(depth=np.zeros((2, 1, 1)), poses=np.tile(np.eye(4), (2, 1, 1)), dynamic=None,
                            symmetry=SimpleNamespace(quality=quality))
        TrackedMotion()._refine(SimpleNamespace(K=K, rgb=np.zeros((2, 1, 1, 3))), x, None, np.eye(4), 1)
    assert seen == [weights[0], weights[0], weights[1]] and weights[1] < weights[0]


@pytest.mark.parametrize("start_err_deg", [0.0, 3.0])
def test_a_pose_the_pixels_contradict_is_replaced_by_their_fit(start_err_deg):
    from egotraj_builders.stages.clouds import make_cloud
    from egotraj_builders.stages.motion import _Look

    from egotraj_data.geometry import backproject_depth

    centre = np.array([0.0, 0.02, 0.45])
    truth = se3(np.eye(3), [0.005, 0.0, 0.0]) @ _turn(4.0, centre)
    (f0, f1) = _box_frames(truth)
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    X0 = pts[valid & f0[2]]
    source = make_cloud(X0, voxel=0.003, normal_radius=0.01)
    p1, v1 = backproject_depth(np.nan_to_num(f1[1]), K)
    target = p1[v1 & f1[2]]
    clip = SimpleNamespace(K=K, rgb=np.stack([f0[0], f1[0]]))
    x = SimpleNamespace(poses=np.tile(np.eye(4), (2, 1, 1)), depth=np.stack([f0[1], f1[1]]), symmetry=None)
    wrong = _turn(start_err_deg, centre) @ truth  # what noisy depth can leave the refinement with
    look = _Look()
    out = TrackedMotion()._photometric_polish(clip, x, wrong, wrong, np.eye(4), 1, look, source, target)
    err = np.degrees(Rotation.from_matrix(out[:3, :3] @ truth[:3, :3].T).magnitude())
    assert abs(look.disagree[1] - start_err_deg) < 0.5, look.disagree  # what curation reads: how far apart they are
    if start_err_deg:
        assert err < 0.5, err
    else:
        np.testing.assert_array_equal(out, wrong)  # the pixels agree with it: left alone


def test_a_flat_symmetric_object_records_how_far_the_pixels_put_its_axis(monkeypatch):
    """A lid's turn about its axis comes from the tracks; the pixels' fit of its pose is only compared (curation)."""
    import egotraj_builders.stages.motion as motion
    from egotraj_builders.stages.clouds import make_cloud
    from egotraj_builders.stages.symmetry import Symmetry

    from egotraj_data.geometry import backproject_depth

    centre = np.array([0.0, 0.02, 0.45])
    truth = se3(np.eye(3), [0.005, 0.0, 0.0]) @ _turn(4.0, centre)
    (f0, f1) = _box_frames(truth)
    pts, valid = backproject_depth(np.nan_to_num(f0[1]), K)
    source = make_cloud(pts[valid & f0[2]], voxel=0.003, normal_radius=0.01)
    p1, v1 = backproject_depth(np.nan_to_num(f1[1]), K)
    monkeypatch.setattr(motion, "twist_by_reprojection", lambda M, *a: M)  # the tracks' turn: none here
    lid = Symmetry("axis_symmetric", np.array([1.0, 0.0, 0.0]), 0.0, centre)  # the turn swings this axis
    x = SimpleNamespace(poses=np.tile(np.eye(4), (2, 1, 1)), depth=np.stack([f0[1], f1[1]]), symmetry=lid,
                        points=np.asarray(source.points), tracks=SimpleNamespace(uv=np.zeros((2, 1, 2))))
    clip = SimpleNamespace(K=K, rgb=np.stack([f0[0], f1[0]]))
    wrong = _turn(3.0, centre) @ truth
    flat = (np.zeros((0, 3)), np.zeros((0, 3)))  # no revolved side: a flat lid
    look = motion._Look(surface=flat, source=motion.facing_normals(source, np.zeros(3)))
    out = TrackedMotion()._twist(clip, x, wrong, wrong, np.eye(4), None, None, 1, look, source, p1[v1 & f1[2]])
    np.testing.assert_array_equal(out, wrong)  # the pose is not the pixels'
    assert abs(look.disagree[1] - 3.0) < 0.5, look.disagree  # but how far they put the axis is recorded
    look = motion._Look(surface=flat, source=look.source)
    TrackedMotion(pose_polish_ratio=None)._twist(clip, x, wrong, wrong, np.eye(4), None, None, 1, look, source,
                                                 p1[v1 & f1[2]])
    assert look.disagree == {}  # the pixels' fits off: nothing compared


@pytest.mark.parametrize("refused", [False, True])
def test_a_turn_the_depth_refuses_falls_back_to_the_ordinary_pixel_fit(monkeypatch, refused):
    """Each step also records how far a turn of 5° either way moves the points off the depth (:func:`turn_pin`)."""
    import egotraj_builders.stages.motion as motion

    M, turned, polished = np.eye(4), _turn(20.0, np.zeros(3)), _turn(1.0, np.zeros(3))
    monkeypatch.setattr(motion, "twist_by_photometry", lambda *a, **k: turned)
    monkeypatch.setattr(motion, "pose_by_photometry", lambda starts, *a, **k: (turned, turned) if k.get("unbounded")
                        else turned)
    monkeypatch.setattr(motion, "photometric_cost", lambda P, *a, **k: 1.0)
    monkeypatch.setattr(motion, "least_seen_turn", lambda *a, **k: SeenTurn(0.1, np.array([0.0, 1.0, 0.0])))
    monkeypatch.setattr(motion, "blurred_greys", lambda rgb, cache, frames: {k: ((np.zeros((1, 4, 4)),) * 3,)
                                                                             for k in frames})
    # the depth: the refinement's pose fits; the turn moves the points 2 (refused) or 1.2 (kept) times as far
    monkeypatch.setattr(motion, "depth_residual", lambda P, **k: 1.0 if P is M else (2.0 if refused else 1.2))
    m = TrackedMotion()
    monkeypatch.setattr(m, "_photometric_polish", lambda *a: polished)
    sym = SimpleNamespace(quality="axis_symmetric", axis=np.array([0.0, 1.0, 0.0]), point=np.zeros(3))
    look = motion._Look(surface=(np.zeros((1, 3)), np.zeros((1, 3))), source=(np.zeros((1, 3)), np.zeros((1, 3))))
    x = SimpleNamespace(poses=np.tile(np.eye(4), (3, 1, 1)), depth=np.ones((3, 4, 4)), symmetry=sym)
    clip = SimpleNamespace(K=K, rgb=np.zeros((3, 4, 4, 3), np.uint8))
    out = m._photometric_twist(clip, x, M, M, M, 2, look, np.tile([0.0, 0.0, 0.5], (5, 1)))
    np.testing.assert_allclose(out, polished if refused else turned, atol=1e-12)
    pixel = 0.5 / K[0, 0]  # metres between pixels, half a metre from the camera
    assert look.pins == {2: pytest.approx(np.sqrt((2.0 if refused else 1.2) ** 2 - 1.0) / pixel)}


def test_a_sphere_takes_its_turn_from_the_pixels():
    """A sphere's shape shows none of its rotation: the refinement's is replaced by the pixels' fit."""
    import open3d as o3d
    from egotraj_builders.stages.clouds import make_cloud
    from egotraj_builders.stages.motion import _Look
    from egotraj_builders.stages.symmetry import Symmetry
    from egotraj_builders.synthetic.render import Body, Renderer, Texture

    from egotraj_data.geometry import backproject_depth

    rng = np.random.default_rng(3)
    centre = np.array([0.0, 0.0, 0.40])
    texture = replace(Texture.random(rng, (10, 25)), base=np.full(3, 0.15), accent=np.full(3, 0.85))
    ball = Body.from_mesh("ball", 1, o3d.geometry.TriangleMesh.create_sphere(0.05, resolution=40), texture)
    wall = Body.from_mesh("wall", 2, o3d.geometry.TriangleMesh.create_box(2.0, 2.0, 0.01).translate((-1, -1, 0)),
                          Texture.random(rng, (3, 6)))
    truth = _turn(6.0, centre)
    r, frames = Renderer(K, 320, 240, ss=1), []
    for T in (se3(np.eye(3), centre), truth @ se3(np.eye(3), centre)):
        f = r.render([(ball, T), (wall, se3(np.eye(3), [0.0, 0.0, 0.9]))], np.eye(4))
        frames.append((f.rgb, np.where(f.depth > 0, f.depth, np.nan), f.instance == 1))
    pts, valid = backproject_depth(np.nan_to_num(frames[0][1]), K)
    X0 = pts[valid & frames[0][2]]
    source = make_cloud(X0, voxel=0.003, normal_radius=0.01)
    p1, v1 = backproject_depth(np.nan_to_num(frames[1][1]), K)
    target = p1[v1 & frames[1][2]]
    sym = Symmetry("spherical", np.zeros(3), 0.01, centre)
    clip = SimpleNamespace(K=K, rgb=np.stack([frames[0][0], frames[1][0]]))
    x = SimpleNamespace(poses=np.tile(np.eye(4), (2, 1, 1)), depth=np.stack([frames[0][1], frames[1][1]]),
                        symmetry=sym)
    refined = np.eye(4)  # colored ICP on a sphere: the geometry fits unturned, the colour pulls back to frame 0
    out = TrackedMotion()._twist(clip, x, refined, refined, np.eye(4), X0, None, 1, _Look(), source, target)
    err = np.degrees(Rotation.from_matrix(out[:3, :3] @ truth[:3, :3].T).magnitude())
    assert err < 1.0, err
    assert np.linalg.norm(transform_points(out, centre[None])[0] - centre) < 0.002  # the centre stays put
    # at rest at t-1 (frame 0 again), then the turn; the few tracks a hand leaves start it 30 degrees off, and the
    # refinement keeps that turn (a sphere's geometry cannot see it): the fit starts from t-1's rotation too
    clip = SimpleNamespace(K=K, rgb=np.stack([frames[0][0], frames[0][0], frames[1][0]]))
    x = SimpleNamespace(poses=np.tile(np.eye(4), (3, 1, 1)), symmetry=sym,
                        depth=np.stack([frames[0][1], frames[0][1], frames[1][1]]))
    astray = _turn(30.0, centre)
    out = TrackedMotion()._twist(clip, x, astray, astray, np.eye(4), X0, None, 2, _Look(), source, target)
    err = np.degrees(Rotation.from_matrix(out[:3, :3] @ truth[:3, :3].T).magnitude())
    assert err < 1.0, err


@pytest.mark.parametrize("refused_steps", [0, 1, 2])
def test_turns_the_depth_refuses_refute_the_symmetry_and_the_clip_is_fitted_again(monkeypatch, refused_steps):
    """A spoon taken for a surface of revolution: where the depth refuses its turns, it is refitted as what it is."""
    import egotraj_builders.stages.motion as motion
    from egotraj_builders.stages.symmetry import Symmetry

    monkeypatch.setattr(motion, "make_cloud", lambda *a, **k: None)
    clip, x, xyz, truth = _scene(T=21)
    x = replace(x, symmetry=Symmetry("axis_symmetric", np.array([0.0, 1.0, 0.0]), 0.05, np.array([0, 0, 0.5])))
    seen = []

    def steps(self, clip, x, xyz, ok, source):  # 20 steps with a turn fitted, the first ``refused_steps`` refused
        seen.append(x.symmetry.quality)
        q = {k: np.zeros(len(xyz)) for k in ("refine_fitness", "refined", "turn_fitted", "turn_refused", "turn_pin")}
        if x.symmetry.quality == "axis_symmetric":
            q["turn_fitted"][1:] = 1.0
            q["turn_refused"][1:1 + refused_steps] = 1.0
        return truth, q

    monkeypatch.setattr(TrackedMotion, "fit_steps", steps)
    fit = TrackedMotion(refute_share=0.1).fit(clip, x)  # refuted at 2 refusals in 20 turns, not at 1
    assert fit.refuted == (refused_steps == 2)
    assert seen == (["axis_symmetric", "ok"] if fit.refuted else ["axis_symmetric"])
    assert fit.quality["turn_refused"].sum() == refused_steps  # what refuted it is kept with the refit
    assert fit.quality["turn_fitted"].sum() == 20
    assert not TrackedMotion(refute_share=None).fit(clip, x).refuted


@pytest.mark.parametrize("held_steps", [1, 2])
def test_turns_the_depth_holds_refute_the_symmetry_and_the_clip_is_fitted_again(monkeypatch, held_steps):
    """A mug taken for a surface of revolution: where the depth holds its turn (its handle in view) at a tenth of
    the steps, it is refitted as not symmetric; a step or two of a true can's noise does not refute it."""
    import egotraj_builders.stages.motion as motion
    from egotraj_builders.stages.symmetry import Symmetry

    monkeypatch.setattr(motion, "make_cloud", lambda *a, **k: None)
    clip, x, xyz, truth = _scene(T=21)
    x = replace(x, symmetry=Symmetry("axis_symmetric", np.array([0.0, 1.0, 0.0]), 0.05, np.array([0, 0, 0.5])))
    seen = []

    def steps(self, clip, x, xyz, ok, source):  # 20 steps with a turn fitted, ``held_steps`` of them held
        seen.append(x.symmetry.quality)
        q = {k: np.zeros(len(xyz)) for k in ("refine_fitness", "refined", "turn_fitted", "turn_refused")}
        q["turn_pin"] = np.full(len(xyz), np.nan)
        if x.symmetry.quality == "axis_symmetric":
            q["turn_fitted"][1:] = 1.0
            q["turn_pin"][1:] = 0.3
            q["turn_pin"][1:1 + held_steps] = 1.2
            q["turn_pin"][-1] = np.nan  # not measured: no verdict
        return truth, q

    monkeypatch.setattr(TrackedMotion, "fit_steps", steps)
    fit = TrackedMotion(held_turn=(0.8, 0.1)).fit(clip, x)  # 2 of 20 steps held: refuted; 1: not
    assert fit.refuted == (held_steps == 2)
    assert seen == (["axis_symmetric", "ok"] if fit.refuted else ["axis_symmetric"])
    assert np.nansum(fit.quality["turn_pin"] >= 0.8) == held_steps  # what refuted it is kept with the refit
    seen.clear()
    assert not TrackedMotion(held_turn=None).fit(clip, x).refuted and seen == ["axis_symmetric"]


@pytest.mark.parametrize("refused", [False, True])
def test_a_turn_from_the_tracks_the_depth_refuses_is_not_kept_and_counts_as_refused(monkeypatch, refused):
    """Points that make no revolved side (a lid, or a spoon taken for symmetric): the tracks' turn, checked by depth."""
    import egotraj_builders.stages.motion as motion

    M, turned = np.eye(4), _turn(20.0, np.zeros(3))
    monkeypatch.setattr(motion, "revolved_surface", lambda *a, **k: (np.zeros((0, 3)), np.zeros((0, 3))))
    monkeypatch.setattr(motion, "facing_normals", lambda *a, **k: (np.zeros((1, 3)), np.zeros((1, 3))))
    monkeypatch.setattr(motion, "twist_by_reprojection", lambda *a, **k: turned)
    # the depth: the refinement's pose fits; the turn moves the points 2 (refused) or 1.2 (kept) times as far
    monkeypatch.setattr(motion, "depth_residual", lambda P, **k: 1.0 if P is M else (2.0 if refused else 1.2))
    sym = SimpleNamespace(quality="axis_symmetric", axis=np.array([0.0, 1.0, 0.0]), point=np.zeros(3))
    x = SimpleNamespace(poses=np.tile(np.eye(4), (3, 1, 1)), points=np.zeros((5, 3)), symmetry=sym,
                        tracks=SimpleNamespace(uv=np.zeros((3, 5, 2))))
    look = motion._Look()
    out = TrackedMotion()._twist(SimpleNamespace(K=K), x, M, M, M, np.zeros((5, 3)), np.ones(5, bool), 2, look,
                                 source=object(), target=np.zeros((5, 3)))
    assert out is (M if refused else turned)
    assert look.turned == [2] and look.refused == ([2] if refused else [])
    look = motion._Look()  # no depth test: the tracks' turn as it is, and nothing counted
    out = TrackedMotion(twist_depth_ratio=None)._twist(SimpleNamespace(K=K), x, M, M, M, np.zeros((5, 3)),
                                                       np.ones(5, bool), 2, look, source=object(), target=None)
    assert out is turned and look.turned == [] and look.refused == []


@pytest.mark.parametrize("other, takes_glide", [((0.95, 0.001), True), ((0.95, 0.003), False), ((0.9, 0.001), False)])
def test_each_step_is_also_refined_from_the_glide_and_the_tighter_fit_is_kept(other, takes_glide):
    """The tracks' start (fitness 0.95, RMSE 2 mm) against the glide's: kept where tighter and as complete."""
    clip, x, xyz, truth = _scene(T=5)
    ok, off = np.ones(xyz.shape[:2], bool), _turn(1.0, np.array([0, 0, 0.5]))
    calls = []

    def refine(self, clip, x, source, init, t):  # the first start of a step is the tracks', the second the glide
        calls.append((t, init))
        if [s for s, _ in calls].count(t) == 2:
            return truth[t], *other, np.zeros((0, 3))
        return off @ truth[t], 0.95, 0.002, np.zeros((0, 3))

    m = TrackedMotion(glide_start=True)
    m._refine = refine.__get__(m)
    M, q = m.fit_steps(clip, x, xyz, ok, source=None)
    want = truth if takes_glide else np.stack([np.eye(4)] + [off @ truth[t] for t in range(1, 5)])
    np.testing.assert_allclose(M, want, atol=1e-12)
    glides = [init for i, (t, init) in enumerate(calls) if [s for s, _ in calls[:i + 1]].count(t) == 2]
    np.testing.assert_allclose(glides[0], np.eye(4))  # at rest before step 1 ...
    for t in range(2, 5):  # ... then the last step's motion continued
        np.testing.assert_allclose(glides[t - 1], M[t - 1] @ np.linalg.inv(M[t - 2]) @ M[t - 1], atol=1e-12)
    calls.clear()
    m = TrackedMotion()  # off by default
    m._refine = refine.__get__(m)
    m.fit_steps(clip, x, xyz, ok, source=None)
    assert [t for t, _ in calls] == [1, 2, 3, 4]  # one start per step
    calls.clear()  # a surface of revolution: its shape cannot choose between starts that differ in its turn
    sym = replace(x, symmetry=SimpleNamespace(quality="axis_symmetric"))
    m = TrackedMotion(glide_start=True)
    m._refine = refine.__get__(m)
    m._refine_from(clip, sym, None, truth[2], truth[:2], 2)
    assert len(calls) == 1
