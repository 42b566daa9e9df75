"""USST adapted to object 6DoF: the state-space integration, training through the recipe, sampling."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")

from egotraj_models.so3 import so3_exp, so3_log  # noqa: E402
from egotraj_models.usst import USST, USSTConfig, velocities  # noqa: E402


def test_so3_exp_and_log_are_inverse(rng):
    w = torch.tensor(rng.normal(0, 0.8, (50, 3)))
    torch.testing.assert_close(so3_log(so3_exp(w)), w, atol=1e-6, rtol=0)
    R = so3_exp(w)
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3, dtype=R.dtype).expand_as(R), atol=1e-9, rtol=0)


def test_generation_integrates_the_velocities_the_loss_is_taken_on():
    torch.manual_seed(0)
    m = USST(USSTConfig(hidden=32, layers=1, heads=2, max_steps=6)).eval()
    image, pose0, p0 = torch.rand(2, 3, 64, 64), torch.randn(2, 9), torch.randn(2, 3)
    pos, R = m.generate(image, pose0, p0, 6)
    assert pos.shape == (2, 6, 3) and R.shape == (2, 6, 3, 3)
    torch.testing.assert_close(pos[:, 0], p0)
    mean, _ = m.velocity_gaussians(image, pose0, 5)
    v = velocities(pos, R) / m._scale(pos)
    torch.testing.assert_close(v.float(), mean, atol=1e-4, rtol=1e-4)  # the path's velocities are the means
    a, _ = m.generate(image, pose0, p0, 6, sample=True, generator=torch.Generator().manual_seed(1))
    b, _ = m.generate(image, pose0, p0, 6, sample=True, generator=torch.Generator().manual_seed(2))
    assert (a - b).abs().max() > 0  # draws from the aleatoric Gaussians differ
    text = USST(USSTConfig(hidden=32, layers=1, heads=2, max_steps=6, text_dim=8))
    assert text.text is None  # USST does not read the description unless asked


def test_usst_recipe_trains_reloads_and_fits_better_than_its_start(tmp_path):
    pytest.importorskip("open3d", reason="the synthetic records need egotraj[build]")
    from egotraj_models.seq2seq_train import Seq2SeqRunner
    from egotraj_models.synthetic_records import synthetic_records
    from egotraj_models.train import Recipe, train

    from egotraj_data import metrics

    recs = synthetic_records(32, seed=1, size=32)
    recipe = Recipe.load("models/recipes/usst.yaml", output_dir=str(tmp_path / "run"), epochs=6, lr_other=1e-3,
                         extra={"config": {"hidden": 32, "layers": 1, "heads": 2}})
    fresh = Seq2SeqRunner.new(recs, 20, "usst", hidden=32, layers=1, heads=2)
    out = train(recipe, train_records=recs, val_records=recs[:8])
    runner = Seq2SeqRunner.load(out)
    assert runner.family == "usst" and not runner.cfg.text
    gts = [r["positions"][:20] for r in recs]
    trained = metrics.ade([p[0] for p in runner.predict(recs)], gts)
    start = metrics.ade([p[0] for p in fresh.predict(recs)], gts)
    assert trained < start  # it learns (training ADE)
    preds = runner.predict(recs[:2], samples=3, sample=True)
    assert len(preds[0]) == 3 and preds[0][0].shape == (min(20, len(recs[0]["positions"])), 6)
    np.testing.assert_allclose(preds[0][0][0, :3], recs[0]["positions"][0], atol=1e-5)  # from the initial pose
