"""Captioning with trajectories on tiny, randomly initialised VLMs: sequence layout, label masking, that the
trajectory reaches the model (it disambiguates descriptions the image cannot), training and reloading."""

from __future__ import annotations

import os

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
pytest.importorskip("tokenizers")

from egotraj_models import TrajectoryTokenizer  # noqa: E402
from egotraj_models.adapter import IGNORE  # noqa: E402
from egotraj_models.caption import CaptionVLM, reference  # noqa: E402
from egotraj_models.caption_metrics import MetricUnavailable  # noqa: E402
from egotraj_models.tiny import tiny_text_tokenizer, tiny_vlm  # noqa: E402

DESCRIPTIONS = ["picks up the cup", "pushes the cup forward", "rotates the cup", "shakes the cup"]


def records(n: int, T: int = 3, seed: int = 0, same_image: bool = False):
    """``n`` records whose description is decided by the trajectory alone (``same_image``: one image for all)."""
    rng = np.random.default_rng(seed)
    image = (rng.random((40, 40, 3)) * 255).astype(np.uint8)
    out = []
    for i in range(n):
        k = i % len(DESCRIPTIONS)
        step = np.zeros((T, 3))
        step[:, k % 3] = np.linspace(0, 0.1 * (1 + k), T)
        rv = np.zeros((T, 3))
        rv[:, 2] = np.linspace(0, 0.5 * k, T)
        out.append({"key": f"s{i}", "action_description": f"C {DESCRIPTIONS[k]}.", "positions": step, "rotvecs": rv,
                    "image": image if same_image else (rng.random((40, 40, 3)) * 255).astype(np.uint8)})
    return out


def fitted(recs):
    tok = TrajectoryTokenizer(32, quantiles=(0.0, 1.0))
    return tok.fit([tok.to_6d(r["positions"], r["rotvecs"]) for r in recs])


def tokenizer():
    return tiny_text_tokenizer(["Trajectory:\nAction description:"] + [f" {d}" for d in DESCRIPTIONS] * 5)


@pytest.mark.parametrize("family", ["blip2", "llava", "qwen2_vl"])
@pytest.mark.parametrize("with_trajectory", [True, False])
def test_layout_and_label_mask(family, with_trajectory):
    tok = tokenizer()
    model, improc = tiny_vlm(family, tok)
    recs = records(2)
    vlm = CaptionVLM(model, tok, improc, fitted(recs), with_trajectory=with_trajectory)
    batch = vlm.collate(recs)
    bins = set(vlm.vocab["bins"].tolist()) | {vlm.vocab["begin"], vlm.vocab["end"]}
    for i, r in enumerate(recs):
        ids, lab = batch["input_ids"][i].tolist(), batch["labels"][i]
        kept = lab[lab != IGNORE].tolist()
        assert kept == vlm.target_ids(r) and kept[-1] == tok.eos_token_id
        assert tok.decode(kept[:-1]).strip() == reference(r) == r["action_description"][2:-1]
        assert bool(bins & set(ids)) is with_trajectory  # trajectory tokens in the prompt only when asked
        assert not bins & set(kept)  # and never in the target
    loss = model(**batch).loss
    loss.backward()
    assert torch.isfinite(loss)
    caps = vlm.captions(recs, max_new_tokens=6)
    assert len(caps) == 2 and all(isinstance(c, str) for c in caps)
    assert not any(t in c for c in caps for t in ("<traj_", "<pad>", "</s>"))


def _overfit(vlm, recs, steps=200, stop_below=0.0):
    """Full-batch AdamW for ``steps`` steps, or until the loss is below ``stop_below``; the last loss."""
    batch = vlm.collate(recs)
    opt = torch.optim.AdamW(vlm.model.parameters(), lr=3e-3)
    vlm.model.train()
    for _ in range(steps):
        loss = vlm.model(**batch).loss
        if loss.item() < stop_below:
            break
        opt.zero_grad()
        loss.backward()
        opt.step()
    return loss.item()


def test_the_trajectory_decides_what_the_image_cannot():
    """Four descriptions behind one image: only the captioner that sees the trajectory can learn them."""
    recs = records(8, same_image=True)
    tok = tokenizer()
    model, improc = tiny_vlm("blip2", tok)
    with_t = CaptionVLM(model, tok, improc, fitted(recs), with_trajectory=True)
    _overfit(with_t, recs, stop_below=0.01)
    assert with_t.captions(recs) == [reference(r) for r in recs]
    tok2 = tokenizer()
    model2, improc2 = tiny_vlm("blip2", tok2)
    without = CaptionVLM(model2, tok2, improc2, fitted(recs), with_trajectory=False)
    loss = _overfit(without, recs)
    caps = without.captions(recs)
    assert len(set(caps)) == 1 and sum(c == reference(r) for c, r in zip(caps, recs)) <= 2
    # the mean token loss cannot go below the descriptions' entropy (ln 4 per sample) spread over the target tokens
    n_target = sum(len(without.target_ids(r)) for r in recs)
    assert loss > 0.9 * len(recs) * np.log(4) / n_target


@pytest.mark.parametrize("family", ["blip2", "llava"])
def test_the_image_decides_when_it_carries_the_answer(family):
    """Without trajectories, the image path alone learns four colour-coded descriptions."""
    recs = records(8)
    colours = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0)]
    rng = np.random.default_rng(1)
    for i, r in enumerate(recs):
        img = np.zeros((40, 40, 3), int) + colours[i % 4] + rng.integers(-20, 20, (40, 40, 3))
        r["image"] = np.clip(img, 0, 255).astype(np.uint8)
        r["positions"], r["rotvecs"] = np.zeros((3, 3)), np.zeros((3, 3))  # the trajectory says nothing
    tok = tokenizer()
    model, improc = tiny_vlm(family, tok)
    vlm = CaptionVLM(model, tok, improc, fitted(records(8)), with_trajectory=False)
    _overfit(vlm, recs, stop_below=0.01)
    assert vlm.captions(recs) == [reference(r) for r in recs]


def test_caption_recipe_trains_reloads_and_overrides_the_prompt(tmp_path):
    pytest.importorskip("nltk")
    from egotraj_models.caption import evaluate_captioners
    from egotraj_models.caption_metrics import GloVe
    from egotraj_models.train import Recipe, train
    from egotraj_models.vlm_train import load_trained

    try:
        glove = GloVe()
    except MetricUnavailable as e:
        if os.environ.get("EGOTRAJ_REQUIRE_CAPTION_METRICS") == "1":
            raise
        pytest.skip(str(e))
    tok = tokenizer()
    model, improc = tiny_vlm("llava", tok)
    src = tmp_path / "tiny-llava"
    for obj in (model, tok, improc):
        obj.save_pretrained(src)
    recs = records(8)
    recipe = Recipe(model=str(src), data="unused", task="caption", output_dir=str(tmp_path / "cap"), epochs=2,
                    batch_size=4, warmup_epochs=1, n_bins=32, lr_llm=1e-3, lr_other=1e-3)
    out = train(recipe, train_records=recs, val_records=recs[:4])
    import json

    assert json.loads((out / "egotraj_vlm.json").read_text())["task"] == "caption"
    assert "val_sim_v" in json.loads((out / "best.json").read_text())
    vlm = load_trained(out)
    assert isinstance(vlm, CaptionVLM) and vlm.with_trajectory
    assert not load_trained(out, with_trajectory=False).with_trajectory
    try:
        res = evaluate_captioners([str(out)], recs[:4], with_trajectory=False, impl="nltk", glove=glove)
    except MetricUnavailable as e:
        if os.environ.get("EGOTRAJ_REQUIRE_CAPTION_METRICS") == "1":
            raise
        pytest.skip(str(e))
    row = res["rows"][0]
    assert row["trajectory"] is False and row["n"] == 4 and 0 <= row["sim_v"] <= 1
    assert len(res["predictions"]["cap"]) == 4 and res["predictions"]["cap"][0]["reference"] == "picks up the cup"


def _with_points(recs, seed=0):
    rng = np.random.default_rng(seed)
    cloud = np.concatenate([rng.normal(0, 0.03, (64, 3)) + [0, 0, 0.6], rng.random((64, 3))], 1).astype(np.float32)
    for r in recs:
        r["points"] = cloud
    return recs


def test_point_cloud_captioner_learns_from_the_trajectory_and_reloads(tmp_path):
    """The 3D rows of Tab. 7: the object's cloud through a Point-BERT-style tokenizer into a causal LM."""
    from egotraj_models.pointcloud import PointCloudLM
    from egotraj_models.tiny import tiny_point_lm
    from egotraj_models.vlm_train import load_trained, save_vlm

    recs = _with_points(records(8))
    tok = tokenizer()
    model = tiny_point_lm(tok)
    vlm = CaptionVLM(model, tok, None, fitted(recs), with_trajectory=True)
    assert vlm.family == "point" and vlm.n_image_tokens == 8
    batch = vlm.collate(recs)
    assert batch["points"].shape == (8, 1024, 6) and (batch["input_ids"] == model.point_token_id).sum() == 8 * 8
    _overfit(vlm, recs, steps=300)
    caps = vlm.captions(recs)
    assert caps == [reference(r) for r in recs]
    # the cloud reaches the model: another cloud changes the logits
    b2 = dict(batch, points=batch["points"] + 0.05)
    with torch.no_grad():
        assert not torch.allclose(model(**batch).logits, model(**b2).logits)
    out = tmp_path / "point-cap"
    save_vlm(vlm, out)
    import json

    (out / "egotraj_vlm.json").write_text(json.dumps({"task": "caption", "max_steps": 20, "initial_pose": False,
                                                      "with_trajectory": True}))
    again = load_trained(out)
    assert isinstance(again.model, PointCloudLM) and again.captions(recs) == caps


def test_point_cloud_model_generates_trajectories_too():
    """PointLLM's rows of Tab. 3: the same point LM under the trajectory adapter."""
    from egotraj_models.adapter import TrajectoryVLM
    from egotraj_models.tiny import tiny_point_lm

    recs = _with_points(records(2))
    tok = tokenizer()
    vlm = TrajectoryVLM(tiny_point_lm(tok), tok, None, fitted(recs))
    loss = vlm.model(**vlm.collate(recs)).loss
    loss.backward()
    assert torch.isfinite(loss)
    gens = vlm.generate(recs, max_steps=3)
    assert len(gens) == 2 and all(len(g) == 1 for g in gens)
    assert all(g[0].ok for g in gens), [g[0].reason for g in gens]  # constrained decoding: every output parses
    with pytest.raises(ValueError, match="'points' must be"):
        vlm.collate([dict(recs[0], points=np.zeros((0, 6)))])


def test_point_recipe_builds_a_point_lm_over_a_plain_causal_lm(tmp_path):
    """`visual: points` on a causal-LM checkpoint (no point_lm.json): PointCloudLM.from_lm adds <point_patch>."""
    from egotraj_models.pointcloud import POINT_TOKEN, PointCloudLM
    from egotraj_models.train import Recipe, train
    from egotraj_models.vlm_train import load_trained
    from transformers import OPTConfig, OPTForCausalLM

    tok = tokenizer()
    lm = OPTForCausalLM(OPTConfig(vocab_size=len(tok), hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
                                  ffn_dim=64, word_embed_proj_dim=32, max_position_embeddings=256,
                                  pad_token_id=tok.pad_token_id, bos_token_id=tok.bos_token_id,
                                  eos_token_id=tok.eos_token_id))
    src = tmp_path / "tiny-opt"
    lm.save_pretrained(src)
    tok.save_pretrained(src)
    recs = _with_points(records(4))
    recipe = Recipe(model=str(src), data="unused", visual="points", output_dir=str(tmp_path / "run"), epochs=1,
                    batch_size=2, warmup_epochs=0, n_bins=32, lr_llm=1e-3, lr_other=1e-3)
    out = train(recipe, train_records=recs, val_records=recs[:2])  # the trajectory task, on a point cloud
    vlm = load_trained(out)
    assert isinstance(vlm.model, PointCloudLM) and POINT_TOKEN in vlm.tokenizer.get_vocab()
    assert len(vlm.generate(recs[:1], max_steps=2)[0]) == 1
