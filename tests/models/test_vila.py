"""VILA on transformers' LLaVA classes: a release's layout loads, several images share one prompt, checkpoints reload."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
pytest.importorskip("transformers")
pytest.importorskip("tokenizers")

from egotraj_models.tiny import tiny_text_tokenizer, write_tiny_vila_release  # noqa: E402
from egotraj_models.vila import VilaProjector, _DownSample, is_vila, projector_tensors  # noqa: E402


def _records(n: int = 4, depth: bool = False):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        pos = np.cumsum(rng.normal(0, 0.05, (2, 3)), axis=0)
        rv = np.cumsum(rng.normal(0, 0.2, (2, 3)), axis=0)
        rv[0] = 0
        r = {"action_normalized": f"object {i} moves", "positions": pos, "rotvecs": rv,
             "image": (rng.random((40, 40, 3)) * 255).astype(np.uint8), "fx": 30.0, "fy": 30.0, "cx": 20.0,
             "cy": 20.0, "width": 40, "height": 40}
        if depth:
            r["depth"] = (rng.random((40, 40)) * 2000 + 300).astype(np.uint16)
        out.append(r)
    return out


@pytest.fixture
def release(tmp_path):
    return write_tiny_vila_release(tmp_path / "VILA1.5-tiny", tiny_text_tokenizer())


def test_downsample_concatenates_each_two_by_two_block_and_pads_odd_grids():
    x = torch.arange(9 * 2, dtype=torch.float32).reshape(1, 9, 2)  # a 3 x 3 grid, 2 channels
    y = _DownSample()(x)
    assert y.shape == (1, 4, 8)  # padded to 4 x 4, then 2 x 2 blocks
    grid = torch.nn.functional.pad(x.reshape(3, 3, 2), (0, 0, 0, 1, 0, 1))  # (4, 4, 2)
    for k, (m, q) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):  # VILA's order: column block m, then row block q
        block = grid[2 * q : 2 * q + 2, 2 * m : 2 * m + 2]
        want = torch.cat([block[0, 0], block[0, 1], block[1, 0], block[1, 1]])  # the block's patches row by row
        torch.testing.assert_close(y[0, k], want)


def test_a_release_loads_as_llava_with_vilas_projector(release):
    from egotraj_models.adapter import TrajectoryVLM, detect_family
    from egotraj_models.tokenizer import TrajectoryTokenizer
    from egotraj_models.vlm_train import load_vlm
    from safetensors.torch import load_file

    model, tok, improc = load_vlm(str(release))
    assert is_vila(model) and detect_family(model) == "vila" and type(model).__name__ == "LlavaForConditionalGeneration"
    saved = load_file(release / "mm_projector" / "model.safetensors")
    for k, v in model.model.multi_modal_projector.state_dict().items():
        torch.testing.assert_close(v, saved[k], rtol=0, atol=0)  # VILA's weights, as they are
    llm = load_file(release / "llm" / "model.safetensors")
    torch.testing.assert_close(model.lm_head.weight, llm["lm_head.weight"], rtol=0, atol=0)
    assert not any(p.is_meta for p in model.parameters()) and not any(b.is_meta for b in model.buffers())
    recs = _records(2)
    traj = TrajectoryTokenizer(32, quantiles=(0.0, 1.0))
    traj.fit([traj.to_6d(r["positions"], r["rotvecs"]) for r in recs])
    vlm = TrajectoryVLM(model, tok, improc, traj)
    assert vlm.n_image_tokens == 9  # a 5 x 5 patch grid -> 3 x 3 merged tokens
    batch = vlm.collate(recs)
    out = model(**batch)
    assert torch.isfinite(out.loss)
    flipped = vlm.collate([{**r, "image": 255 - r["image"]} for r in recs])
    with torch.no_grad():
        assert (model(**batch).logits - model(**flipped).logits).abs().max() > 1e-5  # the image reaches the LLM


def test_depth_is_a_second_image_in_the_prompt_through_the_same_tower(release):
    from egotraj_models.adapter import TrajectoryVLM
    from egotraj_models.tokenizer import TrajectoryTokenizer
    from egotraj_models.vlm_train import load_vlm

    model, tok, improc = load_vlm(str(release))
    recs = _records(2, depth=True)
    traj = TrajectoryTokenizer(32, quantiles=(0.0, 1.0))
    traj.fit([traj.to_6d(r["positions"], r["rotvecs"]) for r in recs])
    vlm = TrajectoryVLM(model, tok, improc, traj, depth=True)
    assert not hasattr(model, "depth_encoder")  # no copy: VILA reads both images with its one tower
    batch = vlm.collate(recs)
    assert batch["pixel_values"].shape == (4, 3, 40, 40)  # frame, depth map, frame, depth map
    ids = batch["input_ids"][0].tolist()
    first = [i for i, t in enumerate(ids) if t == vlm.image_token_id]
    assert len(first) == 18 and first[9] - first[8] == 1 + len(vlm.depth_marker)  # "\nDepth:" between the two
    with torch.no_grad():
        a = model(**batch).logits
        b = model(**vlm.collate([{**r, "depth": (r["depth"] // 2).astype(np.uint16)} for r in recs])).logits
    assert (a - b).abs().max() > 1e-5  # the depth image changes the output


def test_vila_recipe_trains_saves_and_reloads_its_projector(release, tmp_path):
    from egotraj_models.cli import model_predictions
    from egotraj_models.train import Recipe, train
    from egotraj_models.vlm_train import load_trained
    from safetensors.torch import load_file

    recs = _records(8, depth=True)
    recipe = Recipe.load("models/recipes/vila-3b.yaml", model=str(release), output_dir=str(tmp_path / "run"),
                         epochs=2, batch_size=4, warmup_epochs=1, n_bins=32, lr_llm=1e-3, lr_other=1e-3, depth=True)
    out = train(recipe, train_records=recs, val_records=recs[:2])
    assert (out / "vila_projector.json").exists()
    saved = projector_tensors(load_file(out / "model.safetensors"))
    start = load_file(release / "mm_projector" / "model.safetensors")
    vlm = load_trained(out)
    assert vlm.family == "vila" and vlm.depth
    proj = vlm.model.model.multi_modal_projector
    assert isinstance(proj, VilaProjector)
    changed = False
    for k, v in proj.state_dict().items():
        torch.testing.assert_close(v, saved[k], rtol=0, atol=0)
        changed |= not torch.equal(v, start[k])
    assert changed  # trained, then reloaded as trained
    greedy, _ = model_predictions(out, recs[:2], samples=1, top_p=0.9, max_steps=2)
    assert all(p is not None and p.shape == (2, 6) for p in greedy)
