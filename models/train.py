"""Fine-tuning recipes (``egotraj train --config recipes/<name>.yaml``) on the transformers ``Trainer``.

A recipe names the model (a local path or Hub id the user supplies; nothing is downloaded in tests),
the data, and the paper's optimisation: AdamW with lr 2e-5 for the LLM and 2e-4 for everything else
(two parameter groups), linear warm-up over 4 epochs, 30 epochs, batch 8, vision encoders frozen, LLM
unfrozen, optional LoRA (peft), bf16 when a GPU is there, and the checkpoint with the best validation
ADE kept (validation Sim_v for ``task: caption``, the description-generation task of Tab. 7). Multi-GPU: ``accelerate launch -m egotraj_data.cli train --config ...``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

STAGE_KEYS = {"epochs", "train", "lora", "lr_llm", "lr_other", "warmup_epochs"}


@dataclass
class Recipe:
    """A fine-tuning recipe: model, data, task and the paper's hyper-parameters."""
    model: str  # "seq2seq", "usst", or a path / Hub id of a BLIP-2, LLaVA, Qwen2-VL or VILA checkpoint
    data: str  # dataset directory or Hub id
    task: str = "trajectory"  # "trajectory" (generate trajectories) or "caption" (generate descriptions)
    with_trajectory: bool = True  # caption task: the trajectory's tokens in the prompt
    visual: str = "image"  # "image" (the VLM's), or "points": a PointCloudLM over the causal LM in `model`
    max_new_tokens: int = 32  # caption task: generation budget
    output_dir: str = "runs/egotraj"
    epochs: float = 30
    batch_size: int = 8
    lr_llm: float = 2e-5
    lr_other: float = 2e-4
    warmup_epochs: float = 4
    weight_decay: float = 0.0
    max_steps_traj: int = 20
    n_bins: int = 256
    rotation: str = "rpy"
    initial_pose: bool = False
    freeze_vision: bool = True
    depth: bool = False  # the paper's depth extension: the depth map through a copy of the image encoder
    lora: dict | None = None  # e.g. {"r": 16, "lora_alpha": 32, "target_modules": ["q_proj", "v_proj"]}
    # a training schedule in stages (MiniGPT-3D's: projector, then LM with LoRA), each {"epochs": ..., "train":
    # a subset of ["projector", "embeddings", "llm"], optional "lora", "lr_llm", "lr_other", "warmup_epochs"};
    # None: one stage training everything but the frozen vision tower
    stages: list | None = None
    train_fraction: float = 1.0
    eval_samples: int = 64
    seed: int = 0
    extra: dict = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path, **overrides) -> Recipe:
        """A recipe from YAML, with non-None ``overrides`` applied; unknown keys are an error."""
        import yaml

        d = yaml.safe_load(Path(path).read_text()) or {}
        d.update({k: v for k, v in overrides.items() if v is not None})
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"{path}: unknown recipe key(s) {sorted(unknown)}")
        for i, st in enumerate(d.get("stages") or []):
            bad = set(st) - STAGE_KEYS
            parts = set(st.get("train", ())) - {"projector", "embeddings", "llm"}
            if bad or parts or "epochs" not in st:
                raise ValueError(f"{path}: stages[{i}]: needs 'epochs'; keys {sorted(STAGE_KEYS)}, train from "
                                 f"['projector', 'embeddings', 'llm'] (got unknown keys {sorted(bad)}, parts "
                                 f"{sorted(parts)})")
        return cls(**d)


def trajectory_records(data: str, split: str, *, fraction: float = 1.0, seed: int = 0) -> list[dict]:
    """Records of a split (all fields), a deterministic fraction of them for data-scaling runs."""
    import egotraj_data

    ds = egotraj_data.load(data, split=split)
    recs = [ds[i] for i in range(len(ds))]
    if fraction < 1.0:
        rng = np.random.default_rng(seed)
        keep = np.sort(rng.permutation(len(recs))[: max(1, int(round(fraction * len(recs))))])
        recs = [recs[i] for i in keep]
    return recs


def param_groups(model, is_llm, lr_llm: float, lr_other: float, weight_decay: float) -> list[dict]:
    """AdamW parameter groups with the paper's learning rates.

    Two AdamW groups of the trainable parameters: those ``is_llm(name)`` selects at ``lr_llm``, the rest at
    ``lr_other`` (the paper: 2e-5 for the language model, 2e-4 for everything else); empty groups are left out.
    """
    llm, other = [], []
    for name, p in model.named_parameters():
        if p.requires_grad:
            (llm if is_llm(name) else other).append(p)
    return [{"params": ps, "lr": lr, "weight_decay": weight_decay}
            for ps, lr in ((llm, lr_llm), (other, lr_other)) if ps]


def keep_best(score, save, out: Path, name: str, *, higher_is_better: bool = False):
    """A ``TrainerCallback`` that scores the model after every epoch and saves it when it is the best so far.

    ``score()`` returns the validation figure (``name`` in ``best.json``); ``save()`` writes the checkpoint into
    ``out``. The first epoch always saves, so a model directory exists even if no score is finite. Call the
    callback's ``write()`` after training to record ``best.json``.
    """
    from transformers import TrainerCallback

    sign = -1.0 if higher_is_better else 1.0

    class KeepBest(TrainerCallback):
        def __init__(self):
            self.best = {"loss": float("inf"), "epoch": None}
            self.offset = 0.0  # epochs of the schedule's earlier stages

        def on_epoch_end(self, args, state, control, model=None, **kw):
            value = sign * float(score())
            if (np.isfinite(value) and value < self.best["loss"]) or self.best["epoch"] is None:
                self.best.update(loss=value if np.isfinite(value) else float("inf"), epoch=self.offset + state.epoch)
                save()
            if model is not None:
                model.train()

        def write(self) -> dict:
            doc = {name: sign * self.best["loss"], "epoch": self.best["epoch"]}
            (out / "best.json").write_text(json.dumps(doc))
            return doc

    return KeepBest()


def _trainer(model, recipe: Recipe, train_ds, collate, groups, callbacks=()):
    import torch
    from transformers import Trainer, TrainingArguments, get_linear_schedule_with_warmup

    steps_per_epoch = max(1, int(np.ceil(len(train_ds) / recipe.batch_size)))
    total = int(np.ceil(steps_per_epoch * recipe.epochs))
    opt = torch.optim.AdamW(groups)
    sched = get_linear_schedule_with_warmup(opt, int(steps_per_epoch * recipe.warmup_epochs), total)
    args = TrainingArguments(output_dir=recipe.output_dir, per_device_train_batch_size=recipe.batch_size,
                             num_train_epochs=recipe.epochs, max_steps=total, logging_steps=max(1, total // 20),
                             save_strategy="no", report_to=[], seed=recipe.seed, remove_unused_columns=False,
                             bf16=torch.cuda.is_available(), dataloader_num_workers=0, disable_tqdm=False)
    return Trainer(model=model, args=args, train_dataset=train_ds, data_collator=collate,
                   optimizers=(opt, sched), callbacks=list(callbacks))


class _ListDataset:
    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def train(recipe: Recipe, *, train_records: list[dict] | None = None, val_records: list[dict] | None = None) -> Path:
    """Train per the recipe; returns the output directory (with the best-validation-ADE checkpoint)."""
    train_records = train_records if train_records is not None else trajectory_records(
        recipe.data, "train", fraction=recipe.train_fraction, seed=recipe.seed)
    if val_records is None:
        try:
            val_records = trajectory_records(recipe.data, "validation")[: recipe.eval_samples]
        except FileNotFoundError:
            val_records = train_records[: recipe.eval_samples]
    out = Path(recipe.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "recipe.json").write_text(json.dumps(asdict(recipe), indent=1))
    from transformers import set_seed

    set_seed(recipe.seed)  # fresh weights (a baseline, new token rows) as reproducible as the training order
    if recipe.model in ("seq2seq", "usst"):
        if recipe.task != "trajectory":
            raise ValueError(f"recipe {recipe.output_dir}: the {recipe.model} baseline only generates trajectories")
        from egotraj_models.seq2seq_train import train_seq2seq

        return train_seq2seq(recipe, train_records, val_records, out)
    from egotraj_models.vlm_train import train_vlm

    return train_vlm(recipe, train_records, val_records, out)
