"""The Seq2Seq baseline, the text-blind baselines, recipes and evaluation tables."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
pytest.importorskip("open3d", reason="the synthetic records need egotraj[build]")

from egotraj_models.baselines import MeanTrajectoryBaseline, StillBaseline  # noqa: E402
from egotraj_models.evaluate import format_table3, format_table5, table3_row, table5_row  # noqa: E402
from egotraj_models.seq2seq import Seq2SeqConfig, Seq2SeqTrajectory, features_to_pose, pose_features  # noqa: E402
from egotraj_models.seq2seq_train import Seq2SeqRunner  # noqa: E402
from egotraj_models.synthetic_records import synthetic_records  # noqa: E402
from egotraj_models.train import Recipe, param_groups, train  # noqa: E402


@pytest.fixture(scope="module")
def recs():
    return synthetic_records(24, seed=1, size=32)


def test_pose_features_roundtrip(rng):
    cfg = Seq2SeqConfig()
    pos = rng.uniform(-0.5, 0.5, (7, 3)) + [0, 0, 1]
    rv = rng.normal(0, 0.6, (7, 3))
    f = pose_features(pos, rv, cfg)
    assert f.min() >= 0 and f.max() <= 1 and f.shape == (7, 9)
    p2, r2 = features_to_pose(f, cfg)
    np.testing.assert_allclose(p2, pos, atol=1e-5)
    from egotraj_data.geometry import geodesic_angle, rotvec_to_matrix

    assert geodesic_angle(rotvec_to_matrix(r2), rotvec_to_matrix(rv)).max() < 1e-4


def test_model_shapes_and_architecture():
    cfg = Seq2SeqConfig(text_dim=16)
    m = Seq2SeqTrajectory(cfg)
    assert len(m.decoder.layers) == 4 and m.decoder.layers[0].self_attn.num_heads == 4 and cfg.hidden == 256
    out = m(torch.randn(2, 16), torch.rand(2, 3, 64, 64), torch.rand(2, 5, 9))
    out["loss"].backward()
    g = m.generate(torch.randn(2, 16), torch.rand(2, 3, 64, 64), torch.rand(2, 9), 6, sample=True)
    assert g.shape == (2, 6, 9) and (g >= 0).all() and (g <= 1).all()


def test_train_with_trainer_and_reload(recs, tmp_path):
    recipe = Recipe(model="seq2seq", data="unused", output_dir=str(tmp_path / "run"), epochs=3, batch_size=8,
                    warmup_epochs=1)
    out = train(recipe, train_records=recs[:16], val_records=recs[16:])
    assert (out / "seq2seq.pt").exists() and (out / "best.json").exists()
    runner = Seq2SeqRunner.load(out)
    preds = runner.predict(recs[16:], samples=3, sample=True)
    assert len(preds) == 8 and len(preds[0]) == 3
    assert preds[0][0].shape == (min(len(recs[16]["positions"]), 20), 6)


def test_two_parameter_groups():
    lin = torch.nn.ModuleDict({"language_model": torch.nn.Linear(2, 2), "projector": torch.nn.Linear(2, 2)})
    groups = param_groups(lin, lambda n: n.startswith("language_model"), 2e-5, 2e-4, 0.0)
    assert [g["lr"] for g in groups] == [2e-5, 2e-4] and all(len(g["params"]) == 2 for g in groups)


def test_baselines_and_tables(recs):
    from egotraj_models.cli import ground_truth

    gts = ground_truth(recs, 20)
    mean = MeanTrajectoryBaseline().fit(gts)
    still = [StillBaseline().predict(g[0, :3], len(g)) for g in gts]
    np.testing.assert_allclose(still[0][:, :3], np.tile(gts[0][0, :3], (len(gts[0]), 1)))
    means = [mean.predict(g[0, :3], len(g)) for g in gts]
    row_still, row_mean = table3_row(still, gts, recs), table3_row(means, gts, recs)
    assert row_still["ade"] > 0 and row_still["n_malformed"] == 0
    row_bad = table3_row([None] + still[1:], gts, recs)
    assert row_bad["n_malformed"] == 1
    t5 = table5_row([[s, s, s] for s in still], gts, ns=(1, 3))
    assert t5["best_of_1_ade"] == pytest.approx(row_still["ade"])
    text = format_table3({"still": row_still, "mean": row_mean}) + format_table5({"still": t5})
    assert "3D ADE" in text and "best-of-3" in text


def test_recipes_ship_with_the_package():
    from egotraj_models.cli import resolve_recipe

    for name in ("seq2seq", "blip2-opt-2.7b", "blip2-opt-2.7b-depth", "llava-1.5-7b", "qwen2-vl-2b", "caption-blip2",
                 "caption-pointcloud"):
        r = Recipe.load(resolve_recipe(f"recipes/{name}.yaml"))
        assert r.epochs == 30 and r.batch_size == 8 and r.warmup_epochs == 4
        if name != "seq2seq":
            assert r.lr_llm == 2e-5 and r.lr_other == 2e-4 and r.freeze_vision
        assert r.depth is name.endswith("-depth")


def test_six_d_features_decode_degenerate_predictions_to_rotations():
    from egotraj_models.seq2seq import six_d_to_matrix

    R = six_d_to_matrix(np.array([[-1.0] * 6, [0.0] * 6, [1, 0, 0, 2, 0, 0]]))  # clamped, zero, parallel
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.tile(np.eye(3), (3, 1, 1)), atol=1e-9)


def test_a_checkpoint_from_before_the_6d_default_reads_rpy(recs, tmp_path):
    import json

    runner = Seq2SeqRunner.new(recs[:8], 20, rotation="rpy")
    runner.save(tmp_path)
    meta = json.loads((tmp_path / "seq2seq_config.json").read_text())
    del meta["config"]["rotation"], meta["family"]  # as written before
    (tmp_path / "seq2seq_config.json").write_text(json.dumps(meta))
    again = Seq2SeqRunner.load(tmp_path)
    assert again.cfg.rotation == "rpy"
    np.testing.assert_allclose(again.predict(recs[:2])[0][0], runner.predict(recs[:2])[0][0], atol=1e-6)


def _turns(n_steps: int, axis, rate: float):
    """(n_steps, 3) positions at rest and rotvecs of a steady turn about ``axis`` at ``rate`` rad a step."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.tile([0.0, 0.0, 0.6], (n_steps, 1)), np.arange(n_steps)[:, None] * rate * a


def test_tangent_steps_stay_rotations_and_the_loss_reads_them_from_the_features():
    from egotraj_models import so3

    torch.manual_seed(0)
    m = Seq2SeqTrajectory(Seq2SeqConfig(text_dim=4, hidden=32, layers=1, heads=2, max_steps=8)).eval()
    assert m.cfg.rotation == "tangent"
    g = m.generate(torch.randn(3, 4), torch.rand(3, 3, 64, 64), torch.tensor([[0.5] * 3 + [1, .5, .5, .5, 1, .5]] * 3), 8,
                   sample=True)
    c0, c1 = g[..., 3:6] * 2 - 1, g[..., 6:9] * 2 - 1  # the 6D features of each step are a rotation's columns
    torch.testing.assert_close(c0.norm(dim=-1), torch.ones(3, 8), atol=1e-5, rtol=0)
    torch.testing.assert_close((c0 * c1).sum(-1), torch.zeros(3, 8), atol=1e-5, rtol=0)
    pos, rv = _turns(6, [0, 1, 1], 0.2)
    cfg = m.cfg
    poses = torch.tensor(pose_features(pos, rv, cfg))[None]
    R = so3.so3_exp(torch.tensor(rv, dtype=torch.float32))[None]
    args = (torch.randn(1, 4), torch.rand(1, 3, 64, 64), poses)
    torch.testing.assert_close(m(*args, rotations=R)["loss"], m(*args)["loss"], atol=1e-4, rtol=0)


def test_tangent_steps_learn_the_turn_the_description_decides():
    """Two descriptions, two turns (about up at 0.15 rad a step; about x the other way): greedy decoding follows."""
    from egotraj_data.geometry import geodesic_angle, rotvec_to_matrix

    torch.manual_seed(0)
    cfg = Seq2SeqConfig(text_dim=2, hidden=32, layers=1, heads=2, max_steps=12, image_size=16)
    m = Seq2SeqTrajectory(cfg)
    turns = [_turns(12, [0, 0, 1], 0.15), _turns(12, [1, 0, 0], -0.15)]
    poses = torch.tensor(np.stack([pose_features(p, r, cfg) for p, r in turns]))
    text, image = torch.eye(2), torch.zeros(2, 3, 16, 16)
    # lr 1e-3 for 600 steps: learned on each of seeds 0-7 (worst 0.11 of 'still'). The earlier 5e-3 for 200 steps
    # learned it on 2 of seeds 0-3 only, so this test passed or failed with the CPU's float kernels (AMD EPYC: failed)
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)
    m.train()
    for _ in range(600):
        opt.zero_grad()
        m(text, image, poses)["loss"].backward()
        opt.step()
    m.eval()
    out = m.generate(text, image, poses[:, 0], 12).numpy()
    for k, (_, rv) in enumerate(turns):
        _, got = features_to_pose(out[k], cfg)
        err = geodesic_angle(rotvec_to_matrix(got), rotvec_to_matrix(rv))
        still = np.linalg.norm(rv, axis=1)
        assert err.mean() < 0.15 * still.mean(), (k, np.degrees(err).round(1))


def test_validation_score_weighs_position_and_rotation_against_still(recs):
    from egotraj_models.cli import ground_truth
    from egotraj_models.evaluate import relative_to_still

    gts = ground_truth(recs, 20)
    still = [StillBaseline().predict(g[0, :3], len(g)) for g in gts]
    assert relative_to_still(gts, gts) == pytest.approx(0.0, abs=1e-6)
    assert relative_to_still(still, gts) == pytest.approx(2.0)
    flat = [np.concatenate([g[:, :3], np.zeros((len(g), 3))], 1) for g in gts]  # no rotation anywhere
    assert relative_to_still(still, flat) == pytest.approx(1.0)
    assert relative_to_still(flat, gts) == pytest.approx(1.0, abs=1e-6)  # right positions, "still" rotations
