"""Trajectory tokens in tiny, randomly initialised BLIP-2 / LLaVA / Qwen2-VL models built from configs."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
transformers = pytest.importorskip("transformers")
tokenizers = pytest.importorskip("tokenizers")

from egotraj_models import TrajectoryTokenizer  # noqa: E402
from egotraj_models.adapter import IGNORE, TrajectoryVLM  # noqa: E402
from egotraj_models.tiny import SPECIAL, tiny_text_tokenizer, tiny_vlm  # noqa: E402, F401


@pytest.fixture(scope="module")
def text_tokenizer():
    return tiny_text_tokenizer


build = tiny_vlm


def records(n: int, T: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        pos = np.cumsum(rng.normal(0, 0.05, (T, 3)), axis=0)
        rv = np.cumsum(rng.normal(0, 0.2, (T, 3)), axis=0)
        rv[0] = pos[0] * 0
        out.append({"action_normalized": f"object {i} moves", "positions": pos, "rotvecs": rv,
                    "image": (rng.random((40, 40, 3)) * 255).astype(np.uint8)})
    return out


def fitted(recs):
    tok = TrajectoryTokenizer(64, quantiles=(0.0, 1.0))
    return tok.fit([tok.to_6d(r["positions"], r["rotvecs"]) for r in recs])


@pytest.mark.parametrize("family", ["blip2", "llava", "qwen2_vl", "vila"])
def test_forward_backward_generate_and_label_mask(family, text_tokenizer):
    tok = text_tokenizer()
    model, improc = build(family, tok)
    old_rows = model.get_input_embeddings().weight.detach().clone()
    recs = records(2)
    vlm = TrajectoryVLM(model, tok, improc, fitted(recs))
    new = model.get_input_embeddings().weight
    assert new.shape[0] == len(tok) == old_rows.shape[0] + 64 + 3
    torch.testing.assert_close(new[: old_rows.shape[0]], old_rows)  # resizing keeps the old embeddings
    batch = vlm.collate(recs)
    # loss only on <traj_begin> .. <traj_end> + EOS; every prompt and image token is masked out
    lab, ids = batch["labels"], batch["input_ids"]
    for i, r in enumerate(recs):
        target = vlm.target_ids(r)
        kept = lab[i][lab[i] != IGNORE].tolist()
        assert kept == target and kept[0] == vlm.vocab["begin"] and kept[-2] == vlm.vocab["end"]
        assert kept[-1] == tok.eos_token_id
    assert not ((ids == vlm.image_token_id) & (lab != IGNORE)).any()
    out = model(**batch)
    out.loss.backward()
    assert torch.isfinite(out.loss)
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    model.zero_grad(set_to_none=True)
    gens = vlm.generate(recs, max_steps=2)
    assert len(gens) == 2 and len(gens[0]) == 1
    sampled = vlm.generate(recs[:1], do_sample=True, top_p=0.9, num_samples=3, max_steps=2, seed=0)
    assert len(sampled[0]) == 3


def test_the_image_reaches_the_model(text_tokenizer):
    tok = text_tokenizer()
    model, improc = build("llava", tok)
    recs = records(1)
    vlm = TrajectoryVLM(model, tok, improc, fitted(recs))
    a = vlm.collate(recs)
    b = vlm.collate([{**recs[0], "image": 255 - recs[0]["image"]}])
    with torch.no_grad():
        la, lb = model(**a).logits, model(**b).logits
    assert (la - lb).abs().max() > 1e-4  # placeholders are in input_ids: the pixels change the output


def test_no_ground_truth_waypoint_leaks_into_the_prompt(text_tokenizer):
    tok = text_tokenizer()
    model, improc = build("blip2", tok)
    recs = records(1, T=4)
    traj = fitted(recs)
    vlm = TrajectoryVLM(model, tok, improc, traj)
    bins = set(vlm.vocab["bins"].tolist())
    assert not bins & set(vlm.prompt_ids(recs[0]))
    target = vlm.target_ids(recs[0])
    parsed = traj.parse(target)
    # the target starts at step 0: decoded step i lines up with ground-truth step i
    np.testing.assert_array_equal(traj.encode(parsed.trajectory), traj.encode(vlm.trajectory_6d(recs[0])))
    vlm2 = TrajectoryVLM(model, tok, improc, traj, initial_pose=True)
    assert len(bins & set(vlm2.prompt_ids(recs[0]))) > 0 and traj.parse(vlm2.target_ids(recs[0])).trajectory.shape[0] == 4


@pytest.mark.parametrize("family", ["blip2", "llava", "qwen2_vl", "vila"])
def test_overfits_eight_samples_to_within_one_bin(family, text_tokenizer):
    """A real learning test: greedy decoding reproduces the 8 training trajectories."""
    tok = text_tokenizer()
    model, improc = build(family, tok)
    recs = records(8, T=2)
    traj = fitted(recs)
    vlm = TrajectoryVLM(model, tok, improc, traj)
    batch = vlm.collate(recs)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(600):
        loss = model(**batch).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        if loss.item() < 0.02:
            break
    gens = vlm.generate(recs, max_steps=2)
    for r, g in zip(recs, gens):
        assert g[0].ok, g[0].reason
        err = np.abs(traj.encode(g[0].trajectory) - traj.encode(vlm.trajectory_6d(r)))
        assert err.max() <= 1


def _tiny_checkpoint(text_tokenizer, tmp_path):
    """A tiny random LLaVA saved as a checkpoint directory, as a user's model would be."""
    tok = text_tokenizer()
    model, improc = build("llava", tok)
    src = tmp_path / "tiny-llava"
    for obj in (model, tok, improc):
        obj.save_pretrained(src)
    return src


def _train_records(n: int = 8, depth: bool = False):
    recs = records(n, T=2)
    rng = np.random.default_rng(3)
    for r in recs:
        r.update(fx=30.0, fy=30.0, cx=20.0, cy=20.0, width=40, height=40)
        if depth:
            r["depth"] = (rng.random((40, 40)) * 2000 + 300).astype(np.uint16)
    return recs


def _recipe(src, tmp_path, **kw):
    from egotraj_models.train import Recipe

    return Recipe(**{"model": str(src), "data": "unused", "output_dir": str(tmp_path / "run"), "epochs": 2,
                     "batch_size": 4, "warmup_epochs": 1, "n_bins": 32, "lr_llm": 1e-3, "lr_other": 1e-3, **kw})


def _tensors(path):
    from safetensors.torch import load_file

    return load_file(path / "model.safetensors")


def test_vlm_recipe_trains_with_trainer_and_reloads(text_tokenizer, tmp_path):
    from egotraj_models.cli import model_predictions
    from egotraj_models.train import train

    recs = _train_records()
    out = train(_recipe(_tiny_checkpoint(text_tokenizer, tmp_path), tmp_path), train_records=recs,
                val_records=recs[:2])
    for f in ("config.json", "trajectory_tokenizer.json", "best.json", "egotraj_vlm.json", "recipe.json"):
        assert (out / f).exists(), f
    greedy, sampled = model_predictions(out, recs[:2], samples=2, top_p=0.9, max_steps=2)
    assert len(greedy) == 2 and len(sampled[0]) == 2
    assert all(p is not None and p.shape == (2, 6) for p in greedy)  # constrained decoding: every output parses


def test_a_depth_checkpoint_reloads_with_its_trained_depth_copy(text_tokenizer, tmp_path):
    from egotraj_models.train import train
    from egotraj_models.vlm_train import load_trained

    recs = _train_records(depth=True)
    out = train(_recipe(_tiny_checkpoint(text_tokenizer, tmp_path), tmp_path, depth=True), train_records=recs,
                val_records=recs[:2])
    saved = {k: v for k, v in _tensors(out).items() if k.startswith("depth_encoder.")}
    assert saved  # the trained depth copy is in the checkpoint
    vlm = load_trained(out)
    assert vlm.depth and vlm.collate(recs[:2])["pixel_values"].shape[1] == 6
    state = vlm.model.state_dict()
    for k, v in saved.items():
        torch.testing.assert_close(state[k], v, rtol=0, atol=0, msg=k)
    # trained apart from the image path: a fresh copy of the image projector would not be these weights
    proj = [k for k in saved if "multi_modal_projector" in k and k.endswith("weight")]
    image_proj = {k[len("depth_encoder.multi_modal_projector."):]: v for k, v in state.items()
                  if "multi_modal_projector" in k and not k.startswith("depth_encoder.")}
    assert proj and all(not torch.equal(saved[k], next(v for n, v in image_proj.items() if k.endswith(n)))
                        for k in proj)
    assert torch.isfinite(vlm.model(**vlm.collate(recs[:2])).loss)


def test_lora_trains_saves_a_merged_checkpoint_and_reloads(text_tokenizer, tmp_path):
    from egotraj_models.cli import model_predictions
    from egotraj_models.train import train

    src = _tiny_checkpoint(text_tokenizer, tmp_path)
    recs = _train_records()
    out = train(_recipe(src, tmp_path, lr_llm=1e-2, lora={"r": 4, "lora_alpha": 8, "target_modules": ["q_proj", "v_proj"]}),
                train_records=recs, val_records=recs[:2])
    base, merged = _tensors(src), _tensors(out)
    assert not any("lora_" in k or "base_layer" in k or "modules_to_save" in k for k in merged)  # a plain checkpoint
    lm = [k for k in base if "language_model" in k and "layers.0.self_attn" in k and k.endswith("weight")]
    q, k_proj = (next(k for k in lm if f"{p}.weight" in k) for p in ("q_proj", "k_proj"))
    assert not torch.equal(merged[q], base[q])  # the LoRA update is merged into the target modules
    torch.testing.assert_close(merged[k_proj], base[k_proj], rtol=0, atol=0)  # and only into them
    greedy, _ = model_predictions(out, recs[:2], samples=1, top_p=0.9, max_steps=2)
    assert all(p is not None and p.shape == (2, 6) for p in greedy)


@pytest.mark.parametrize("family", ["blip2", "llava"])
def test_depth_goes_through_a_copy_of_the_image_encoder(family, text_tokenizer):
    tok = text_tokenizer()
    model, improc = build(family, tok)
    recs = records(2)
    for r in recs:
        r["depth"] = (np.random.default_rng(0).random((40, 40)) * 2000 + 300).astype(np.uint16)
    plain = TrajectoryVLM(model, text_tokenizer(), improc, fitted(recs)).n_image_tokens
    vlm = TrajectoryVLM(model, tok, improc, fitted(recs), depth=True)
    assert vlm.n_image_tokens == 2 * plain
    batch = vlm.collate(recs)
    assert batch["pixel_values"].shape[1] == 6
    out = model(**batch)
    out.loss.backward()
    enc = model.depth_encoder
    grads = [p.grad for p in enc.parameters() if p.grad is not None]
    assert grads and any(g.abs().sum() > 0 for g in grads)  # the depth copy is trained
    tower = "vision_tower" if family == "llava" else "vision_model"
    original = (model.model if family == "llava" else model)._modules[tower]
    assert enc[tower] is not original  # a copy, not the RGB encoder
    with torch.no_grad():
        a = model(**batch).logits
        recs2 = [{**r, "depth": (r["depth"] // 2).astype(np.uint16)} for r in recs]
        b = model(**vlm.collate(recs2)).logits
    assert (a - b).abs().max() > 1e-5  # depth changes the output
