"""Training in stages (MiniGPT-3D's schedule): the projector first, then the LM with LoRA."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
pytest.importorskip("transformers")
pytest.importorskip("peft")

from egotraj_models.tiny import tiny_point_lm, tiny_text_tokenizer  # noqa: E402


def _records(n: int = 8):
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.normal(0, 0.03, (64, 3)) + [0, 0, 0.6], rng.random((64, 3))], 1).astype(np.float32)
    out = []
    for i in range(n):
        pos = np.cumsum(rng.normal(0, 0.05, (2, 3)), axis=0)
        rv = np.cumsum(rng.normal(0, 0.2, (2, 3)), axis=0)
        rv[0] = 0
        out.append({"action_normalized": f"object {i} moves", "positions": pos, "rotvecs": rv, "points": cloud,
                    "fx": 30.0, "fy": 30.0, "cx": 20.0, "cy": 20.0, "width": 40, "height": 40})
    return out


def _lm_checkpoint(tmp_path):
    tok = tiny_text_tokenizer()
    src = tmp_path / "tiny-lm"
    tiny_point_lm(tok).lm.save_pretrained(src)
    tok.save_pretrained(src)
    return src


def test_each_stage_trains_only_its_parts():
    from egotraj_models.vlm_train import _set_trainable, _with_lora

    model = tiny_point_lm(tiny_text_tokenizer())
    _set_trainable(model, {"projector", "embeddings"}, freeze_vision=True)
    train = {n for n, p in model.named_parameters() if p.requires_grad}
    assert all(n in train for n, _ in model.point_tokenizer.named_parameters(prefix="point_tokenizer"))
    assert any("embed_tokens" in n for n in train) and not any("self_attn" in n for n in train)
    lora = _with_lora(model, {"r": 2, "lora_alpha": 4, "target_modules": ["q_proj", "v_proj"]})
    _set_trainable(lora, {"projector", "llm"}, freeze_vision=True)
    train = {n for n, p in lora.named_parameters() if p.requires_grad}
    assert any("lora_A" in n for n in train) and any("point_tokenizer" in n for n in train)
    assert not any("q_proj.base_layer" in n or "k_proj" in n for n in train)  # the LM itself stays frozen


def test_minigpt3d_recipe_runs_both_stages_and_saves_a_merged_model(tmp_path):
    from egotraj_models.cli import model_predictions
    from egotraj_models.train import Recipe, train
    from safetensors.torch import load_file

    src = _lm_checkpoint(tmp_path)
    recipe = Recipe.load("models/recipes/minigpt3d.yaml", model=str(src), output_dir=str(tmp_path / "run"),
                         batch_size=4, n_bins=32, lr_llm=1e-2, lr_other=1e-3)
    recipe.stages = [{**recipe.stages[0], "epochs": 1},
                     {**recipe.stages[1], "epochs": 1, "lora": {**recipe.stages[1]["lora"], "target_modules": ["q_proj"]}}]
    recs = _records()
    out = train(recipe, train_records=recs, val_records=recs[:2])
    base, merged = load_file(src / "model.safetensors"), load_file(out / "model.safetensors")
    q = next(k for k in base if "layers.0.self_attn.q_proj.weight" in k)
    k_ = q.replace("q_proj", "k_proj")
    assert not torch.equal(merged[q], base[q])  # stage 2's LoRA update, merged
    torch.testing.assert_close(merged[k_], base[k_], rtol=0, atol=0)  # neither stage trains the rest of the LM
    assert (out / "point_tokenizer.pt").exists()
    greedy, _ = model_predictions(out, recs[:2], samples=1, top_p=0.9, max_steps=2)
    assert all(p is not None and p.shape == (2, 6) for p in greedy)


def test_a_stage_with_an_unknown_part_is_refused(tmp_path):
    from egotraj_models.train import Recipe

    bad = tmp_path / "bad.yaml"
    bad.write_text("model: x\ndata: y\nstages:\n  - {epochs: 1, train: [vision]}\n")
    with pytest.raises(ValueError, match=r"stages\[0\]"):
        Recipe.load(bad)
