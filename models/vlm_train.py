"""Fine-tuning a VLM with trajectory tokens (BLIP-2, LLaVA-style, Qwen2-VL-style) on the Trainer."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

LLM_MARKERS = ("language_model", "lm_head")  # + PointCloudLM's "lm." prefix
VISION_MARKERS = ("vision_model", "vision_tower", "visual", "vision_encoder")
EMBED_MARKERS = ("embed_tokens", "lm_head")


def load_vlm(path: str, *, points: bool = False):
    """Load a model, tokenizer and image processor.

    Model, tokenizer and image processor (``None`` for point-cloud models) from a local path or Hub id
    (the user supplies the weights). ``points``: build a :class:`PointCloudLM` over the causal LM at ``path``;
    a directory holding ``point_lm.json`` is always loaded as one.
    """
    from egotraj_models import vila
    from transformers import AutoImageProcessor, AutoModelForImageTextToText, AutoTokenizer

    if (Path(path) / vila.MARKER).exists():
        return vila.load_vila_checkpoint(path)
    release = _hub_vila(path)  # a local path unchanged; a Hub VILA release's snapshot
    if vila.is_vila_release(release):
        return vila.load_vila_release(release)
    if (Path(path) / "point_lm.json").exists():
        from egotraj_models.pointcloud import PointCloudLM

        return PointCloudLM.from_pretrained(path), AutoTokenizer.from_pretrained(path), None
    if points:
        from egotraj_models.pointcloud import PointCloudLM

        return (*PointCloudLM.from_lm(path), None)
    return (AutoModelForImageTextToText.from_pretrained(path), AutoTokenizer.from_pretrained(path),
            AutoImageProcessor.from_pretrained(path))


def _hub_vila(path: str) -> str:
    """The local snapshot of a Hub VILA release (``llava_llama`` in its config.json), or ``path`` unchanged."""
    if Path(path).exists() or path.count("/") != 1:
        return path
    from huggingface_hub import hf_hub_download, snapshot_download
    from huggingface_hub.errors import EntryNotFoundError, LocalEntryNotFoundError, RepositoryNotFoundError

    try:
        cfg = json.loads(Path(hf_hub_download(path, "config.json")).read_text())
    except (EntryNotFoundError, LocalEntryNotFoundError, RepositoryNotFoundError, OSError):
        return path
    return snapshot_download(path) if cfg.get("model_type") == "llava_llama" else path


def save_vlm(vlm, out: Path) -> None:
    """Write the model, tokenizer and image processor to ``out``."""
    from egotraj_models import vila

    out.mkdir(parents=True, exist_ok=True)
    vlm.model.save_pretrained(out)
    if vila.is_vila(vlm.model):
        vila.save_projector_spec(vlm.model, out)
    vlm.tokenizer.save_pretrained(out)
    if vlm.image_processor is not None:
        vlm.image_processor.save_pretrained(out)
    vlm.traj.save(out / "trajectory_tokenizer.json")


def make_adapter(model, tok, improc, traj, *, task: str = "trajectory", max_steps: int = 20,
                 initial_pose: bool = False, with_trajectory: bool = True, max_new_tokens: int = 32,
                 depth: bool = False):
    """The adapter for ``task``: :class:`TrajectoryVLM` (generate trajectories) or :class:`CaptionVLM`."""
    if task == "caption":
        if depth:
            raise ValueError("the depth extension is for the trajectory task")
        from egotraj_models.caption import CaptionVLM

        return CaptionVLM(model, tok, improc, traj, max_steps=max_steps, with_trajectory=with_trajectory,
                          max_new_tokens=max_new_tokens)
    if task != "trajectory":
        raise ValueError(f"task must be 'trajectory' or 'caption', got {task!r}")
    from egotraj_models.adapter import TrajectoryVLM

    return TrajectoryVLM(model, tok, improc, traj, max_steps=max_steps, initial_pose=initial_pose, depth=depth)


def _saved_tensors(path: Path, prefix: str) -> dict:
    """The tensors under ``prefix`` in a ``save_pretrained`` directory (one or sharded safetensors files)."""
    from safetensors.torch import load_file

    index = path / "model.safetensors.index.json"
    files = sorted(set(json.loads(index.read_text())["weight_map"].values())) if index.exists() else [
        "model.safetensors"]
    out = {}
    for f in files:
        out.update({k: v for k, v in load_file(path / f).items() if k.startswith(prefix)})
    return out


def _restore_depth_encoder(model, path: Path) -> None:
    """Load the trained depth copy into the one the adapter rebuilt (``from_pretrained`` skips its weights)."""
    saved = _saved_tensors(path, "depth_encoder.")
    want = {k for k in model.state_dict() if k.startswith("depth_encoder.")}
    if not saved or set(saved) != want:
        raise ValueError(f"{path}: the checkpoint's depth_encoder weights ({len(saved)}) are not the model's "
                         f"({len(want)}); was it trained with depth: true?")
    model.load_state_dict(saved, strict=False)


def _with_lora(model, lora: dict):
    """``model`` wrapped for LoRA (peft), ``lora`` being the ``LoraConfig`` keywords.

    The embeddings and output layer train in full (they hold the new trajectory tokens, whose rows would
    otherwise keep their initial values) unless ``lora`` sets ``modules_to_save``.
    """
    from peft import LoraConfig, get_peft_model

    cfg = {"modules_to_save": ["embed_tokens", "lm_head"], **lora}
    return get_peft_model(model, LoraConfig(**cfg))


def _merged(vlm):
    """The adapter with its LoRA weights merged into a copy of the model (saved as a plain checkpoint)."""
    import copy

    if not hasattr(vlm.model, "merge_and_unload"):
        return vlm
    plain = copy.copy(vlm)
    plain.model = copy.deepcopy(vlm.model).merge_and_unload()
    return plain


def load_trained(path: str | Path, **overrides):
    """Load a fine-tuned model directory as an adapter.

    A fine-tuned model directory written by :func:`train_vlm` -> a ready adapter (``overrides``: e.g.
    ``with_trajectory=False`` to evaluate a captioner without the trajectory in its prompt).
    """
    from egotraj_models.tokenizer import TrajectoryTokenizer

    meta_file = Path(path) / "egotraj_vlm.json"
    if not meta_file.exists():
        raise FileNotFoundError(f"{meta_file}: not a model directory written by egotraj train")
    model, tok, improc = load_vlm(str(path))
    meta = {"task": "trajectory", **json.loads(meta_file.read_text()), **overrides}
    vlm = make_adapter(model, tok, improc, TrajectoryTokenizer.load(Path(path) / "trajectory_tokenizer.json"),
                       **meta)
    if meta.get("depth") and vlm.family != "vila":  # VILA reads depth as a second image: no copy to restore
        _restore_depth_encoder(model, Path(path))
    return vlm


def train_vlm(recipe, train_records, val_records, out: Path) -> Path:
    """Fine-tune per the recipe (paper's optimisation); keep the best-validation checkpoint in ``out``.

    With ``recipe.stages`` each stage trains its parts with its own optimiser and warm-up; the checkpoint
    kept is the best epoch of the last stage (the earlier ones prepare it, as MiniGPT-3D's do).
    """
    from egotraj_models.tokenizer import TrajectoryTokenizer
    from egotraj_models.train import _ListDataset, _trainer, keep_best, param_groups

    model, tok, improc = load_vlm(recipe.model, points=recipe.visual == "points")
    traj = TrajectoryTokenizer(recipe.n_bins, rotation=recipe.rotation)
    traj.fit([traj.to_6d(r["positions"][: recipe.max_steps_traj], r["rotvecs"][: recipe.max_steps_traj])
              for r in train_records])
    meta = {"task": recipe.task, "max_steps": recipe.max_steps_traj, "initial_pose": recipe.initial_pose,
            "depth": recipe.depth}
    if recipe.task == "caption":
        meta.update(with_trajectory=recipe.with_trajectory, max_new_tokens=recipe.max_new_tokens)
    vlm = make_adapter(model, tok, improc, traj, **meta)
    (out / "egotraj_vlm.json").write_text(json.dumps(meta))
    score, name = _validation_score(vlm, recipe, val_records)
    best = keep_best(score, lambda: save_vlm(_merged(vlm), out), out, name, higher_is_better=recipe.task == "caption")
    stages = recipe.stages or [{"epochs": recipe.epochs, "train": ["projector", "llm"], "lora": recipe.lora}]
    for k, stage in enumerate(stages):
        if k == len(stages) - 1 and k:  # the checkpoint is the final stage's best; earlier stages align
            best.best = {"loss": float("inf"), "epoch": None}
        sub = replace(recipe, **{k: stage[k] for k in ("epochs", "lr_llm", "lr_other", "warmup_epochs") if k in stage})
        if stage.get("lora") and not hasattr(vlm.model, "peft_config"):
            vlm.model = _with_lora(vlm.model, stage["lora"])
        _set_trainable(vlm.model, set(stage.get("train", ("projector", "llm"))), recipe.freeze_vision)
        groups = param_groups(vlm.model, _is_llm, sub.lr_llm, sub.lr_other, recipe.weight_decay)
        _trainer(vlm.model, sub, _ListDataset(train_records), vlm.collate, groups, [best]).train()
        best.offset += sub.epochs
    best.write()
    return out


def _is_llm(name: str) -> bool:
    """Whether a parameter belongs to the language model (PointCloudLM's ``lm.``, under peft's prefix too)."""
    return any(m in name for m in LLM_MARKERS) or ".lm." in f".{name}"


def _set_trainable(model, parts: set, freeze_vision: bool) -> None:
    """Which parameters train in a stage of the schedule.

    ``parts``: ``"llm"`` the language model (under LoRA only its adapters and peft's ``modules_to_save``),
    ``"embeddings"`` its input and output embeddings (where the new trajectory tokens live; with ``"llm"``
    too), ``"projector"`` everything else (projector, Q-Former, point or depth encoders). Vision towers stay
    frozen under ``freeze_vision``.
    """
    lora = hasattr(model, "peft_config")
    for name, p in model.named_parameters():
        peft_ok = not lora or not _is_llm(name) or "lora_" in name or "modules_to_save" in name
        if freeze_vision and any(m in name for m in VISION_MARKERS):
            p.requires_grad_(False)
        elif any(m in name for m in EMBED_MARKERS):
            p.requires_grad_(bool(parts & {"llm", "embeddings"}) and peft_ok)
        elif _is_llm(name):
            p.requires_grad_("llm" in parts and peft_ok)
        else:
            p.requires_grad_("projector" in parts)


def _validation_score(vlm, recipe, val_records):
    """Checkpoint selection: validation Sim_v (the paper's verb metric) for captioning, greedy ADE otherwise."""
    from egotraj_data import metrics

    if recipe.task == "caption":
        from egotraj_models.caption import reference
        from egotraj_models.caption_metrics import GloVe, sim_v

        glove = GloVe(recipe.extra.get("glove"))
        return (lambda: sim_v(vlm.captions(val_records), [reference(r) for r in val_records], glove)["score"],
                "val_sim_v")

    def ade() -> float:
        gens = vlm.generate(val_records)
        preds = [g[0].trajectory if g[0].ok else None for g in gens]
        gts = [r["positions"][: recipe.max_steps_traj] for r in val_records]
        return metrics.ade(preds, gts, on_invalid="ignore") if any(p is not None for p in preds) else float("inf")

    return ade, "val_ade"
