"""Trajectory tokens in Hugging Face VLMs: vocabulary extension, sample formatting, label masking, generation.

One small adapter over a transformers model + its tokenizer and image processor, for three families:
``blip2`` (``Blip2ForConditionalGeneration``: ``num_query_tokens`` image placeholders), ``llava``
(``LlavaForConditionalGeneration``: one placeholder per vision patch) and ``qwen2_vl``
(``Qwen2VLForConditionalGeneration``: ``<|vision_start|>`` + merged-patch placeholders +
``<|vision_end|>``, with ``image_grid_thw`` and ``mm_token_type_ids``). The sequence is
``[image placeholders] prompt <traj_begin> T×6 bin tokens <traj_end> EOS``; the loss is on the
trajectory tokens and EOS only. Unlike the official release, the prompt never contains a ground-truth
waypoint unless ``initial_pose=True`` asks for the initial pose, and even then the target starts at
step 0, so generated step i is compared with ground-truth step i.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from egotraj_models.tokenizer import ParsedTrajectory, TrajectoryTokenizer

IGNORE = -100
PROMPT = "Action description: {text}\nTrajectory:"


def detect_family(model) -> str:
    """The VLM family of a model: ``blip2``, ``llava``, ``qwen2_vl``, ``vila`` or ``point``."""
    from egotraj_models.vila import is_vila

    name = type(model).__name__.lower()
    if name == "pointcloudlm":
        return "point"
    if is_vila(model):
        return "vila"
    for fam in ("blip2", "llava", "qwen2_vl", "qwen2vl"):
        if fam in name:
            return "qwen2_vl" if fam == "qwen2vl" else fam
    raise ValueError(f"unsupported model class {type(model).__name__}; supported: BLIP-2, LLaVA, Qwen2-VL, "
                     "PointCloudLM (egotraj_models.pointcloud)")


@dataclass
class Encoded:
    """One encoded sample: token ids, labels (-100 where no loss) and its image tensors."""
    input_ids: list[int]
    labels: list[int]
    image: dict  # family-specific image tensors for this sample


class TrajectoryVLM:
    """Adapter: adds the trajectory tokens to ``tokenizer``, resizes ``model``'s embeddings (old rows kept).

    Args:
        model: a transformers VLM (BLIP-2, LLaVA-style or Qwen2-VL-style).
        tokenizer: its text tokenizer (a fast tokenizer with pad and eos tokens).
        image_processor: its image processor (``processor.image_processor``).
        traj_tokenizer: a fitted :class:`TrajectoryTokenizer`.
        max_steps: trajectories are cut to this many steps (the paper's 20).
        initial_pose: put the initial pose's tokens in the prompt.
    """

    def __init__(self, model, tokenizer, image_processor, traj_tokenizer: TrajectoryTokenizer, *,
                 max_steps: int = 20, initial_pose: bool = False, prompt: str = PROMPT, depth: bool = False):
        self.model, self.tokenizer, self.image_processor = model, tokenizer, image_processor
        self.traj, self.max_steps, self.initial_pose, self.prompt = traj_tokenizer, max_steps, initial_pose, prompt
        self.family = detect_family(model)
        self.depth = depth
        self.vocab = traj_tokenizer.add_to(tokenizer)
        if tokenizer.pad_token_id is None or tokenizer.eos_token_id is None:
            raise ValueError("the tokenizer needs pad and eos tokens")
        model.resize_token_embeddings(len(tokenizer), mean_resizing=False)
        cfg = model.config
        if self.family == "blip2":
            self.image_token_id, self.n_image_tokens = cfg.image_token_index, cfg.num_query_tokens
        elif self.family == "point":  # the object's first-frame cloud in place of the image
            self.image_token_id, self.n_image_tokens = model.point_token_id, model.n_groups
            if depth:
                raise ValueError("depth=True is for image models; a point cloud already carries the depth")
        elif self.family == "llava":
            v = cfg.vision_config
            self.image_token_id = cfg.image_token_id
            self.n_image_tokens = (v.image_size // v.patch_size) ** 2 + (
                1 if cfg.vision_feature_select_strategy == "full" else 0)
        elif self.family == "vila":  # no CLS token; VILA's projector merges 2 x 2 patches
            v = cfg.vision_config
            self.image_token_id = cfg.image_token_id
            self.n_image_tokens = model.model.multi_modal_projector.tokens_per_image(v.image_size // v.patch_size)
        else:
            self.image_token_id = cfg.image_token_id
            self.vision_start, self.vision_end = cfg.vision_start_token_id, cfg.vision_end_token_id
        if depth and self.family == "vila":  # VILA: the depth map is a second image in the prompt
            self.depth_marker = tokenizer.encode("\nDepth:", add_special_tokens=False)
        elif depth:  # the paper's extension: depth through a copy of the image encoder, features concatenated
            from egotraj_models.depth import add_depth_encoder

            add_depth_encoder(model, self.family)
            self.n_image_tokens *= 2

    # ------------------------------------------------------------------------------------ format
    def trajectory_6d(self, record: dict) -> np.ndarray:
        """The record's (T, 6) pose trajectory, at most ``max_steps`` steps."""
        return self.traj.to_6d(record["positions"][: self.max_steps], record["rotvecs"][: self.max_steps])

    def prompt_ids(self, record: dict) -> list[int]:
        """Token ids of the text prompt (and the initial pose's bins, with ``initial_pose``)."""
        text = record.get("action_normalized") or record.get("action_description", "")
        ids = self.tokenizer.encode(self.prompt.format(text=text), add_special_tokens=False)
        if self.initial_pose:
            ids += self.traj.to_vocab_ids(self.trajectory_6d(record)[:1], with_special=False)
        return ids

    def target_ids(self, record: dict) -> list[int]:
        """Token ids of the target: the trajectory's tokens and EOS."""
        return self.traj.to_vocab_ids(self.trajectory_6d(record)) + [self.tokenizer.eos_token_id]

    def _visual(self, record: dict) -> tuple[list[int], dict]:
        if self.family == "point":
            from egotraj_models.pointcloud import cloud_tensor

            return [self.image_token_id] * self.n_image_tokens, {"points": cloud_tensor(record)}
        return self._image(record["image"])

    def _image(self, image: np.ndarray) -> tuple[list[int], dict]:
        if self.family == "qwen2_vl":
            out = self.image_processor(images=[image], return_tensors="pt")
            thw = out["image_grid_thw"]
            merge = getattr(self.image_processor, "merge_size", 2)
            n = int(thw.prod()) // merge**2
            return [self.vision_start] + [self.image_token_id] * n + [self.vision_end], {
                "pixel_values": out["pixel_values"], "image_grid_thw": thw}
        out = self.image_processor(images=[image], return_tensors="pt")
        return [self.image_token_id] * self.n_image_tokens, {"pixel_values": out["pixel_values"]}

    def encode(self, record: dict, *, with_target: bool = True) -> Encoded:
        """Encode a record for training (``with_target``) or for generation."""
        placeholders, image = self._visual(record)
        if self.depth:
            import torch
            from egotraj_models.depth import depth_to_image

            depth_ph, d = self._image(depth_to_image(record["depth"]))
            if self.family == "vila":  # interleaved: frame, "Depth:", depth map, one vision tower for both
                image = {"pixel_values": torch.cat([image["pixel_values"], d["pixel_values"]], dim=0)}
                placeholders = placeholders + self.depth_marker + depth_ph
            else:  # 6 channels: the depth copy of the encoder takes the last 3
                image = {"pixel_values": torch.cat([image["pixel_values"], d["pixel_values"]], dim=1)}
                placeholders = [self.image_token_id] * self.n_image_tokens
        prompt = placeholders + self.prompt_ids(record)
        target = self.target_ids(record) if with_target else []
        return Encoded(prompt + target, [IGNORE] * len(prompt) + target, image)

    # ----------------------------------------------------------------------------------- collate
    def collate(self, records: list[dict], *, with_target: bool = True, pad_left: bool = False) -> dict:
        """A padded batch: ``input_ids``, ``attention_mask``, ``labels`` (-100 off-target) and image tensors."""
        import torch

        enc = [self.encode(r, with_target=with_target) for r in records]
        n = max(len(e.input_ids) for e in enc)
        pad = self.tokenizer.pad_token_id
        ids = torch.full((len(enc), n), pad, dtype=torch.long)
        labels = torch.full((len(enc), n), IGNORE, dtype=torch.long)
        mask = torch.zeros((len(enc), n), dtype=torch.long)
        for i, e in enumerate(enc):
            L = len(e.input_ids)
            sl = slice(n - L, n) if pad_left else slice(0, L)
            ids[i, sl] = torch.tensor(e.input_ids)
            labels[i, sl] = torch.tensor(e.labels)
            mask[i, sl] = 1
        batch = {"input_ids": ids, "attention_mask": mask}
        if with_target:
            batch["labels"] = labels
        for key in enc[0].image:  # pixel_values (+ image_grid_thw), or points
            batch[key] = torch.cat([e.image[key] for e in enc])
        if self.family == "qwen2_vl":
            batch["mm_token_type_ids"] = (ids == self.image_token_id).int()
        return batch

    def on_device(self, batch: dict) -> dict:
        """Move the batch's tensors to the model's device.

        The batch's tensors moved to the model's device (the Trainer moves the model to the GPU; generation
        in a validation callback gets CPU tensors from :meth:`collate`).
        """
        device = next(self.model.parameters()).device
        return {k: v.to(device) for k, v in batch.items()}

    # -------------------------------------------------------------------------------- generation
    def generate(self, records: list[dict], *, do_sample: bool = False, top_p: float = 0.9,
                 num_samples: int = 1, max_steps: int | None = None, seed: int | None = None,
                 constrained: bool = True) -> list[list[ParsedTrajectory]]:
        """Trajectories for each record (``num_samples`` each): greedy, or nucleus sampling with ``top_p``.

        ``constrained`` restricts every step to what the trajectory grammar allows (begin, whole steps of 6
        bins, end, EOS), so every output parses; ``False`` lets the model write anything and counts what does
        not parse (``ParsedTrajectory.ok``).
        """
        import torch

        if seed is not None:
            torch.manual_seed(seed)
        batch = self.on_device(self.collate(records, with_target=False, pad_left=True))
        steps = max_steps or self.max_steps
        per_step = 6 + (1 if self.traj.use_sep else 0)
        gen = {"max_new_tokens": steps * per_step + 3, "do_sample": do_sample, "num_return_sequences": num_samples,
               "pad_token_id": self.tokenizer.pad_token_id, "eos_token_id": self.tokenizer.eos_token_id}
        if do_sample:
            gen["top_p"] = top_p
        if constrained:
            # the ids the hook sees: prompt + new ones, or only the new ones where the LM is fed embeddings
            start = 0 if self.family == "point" else batch["input_ids"].shape[1]
            eos = self.tokenizer.eos_token_id
            gen["prefix_allowed_tokens_fn"] = lambda _, ids: self.traj.allowed_next(ids[start:].tolist(), steps, eos)
        self.model.eval()
        with torch.no_grad():
            out = self.model.generate(**batch, **gen)
        new = out[:, batch["input_ids"].shape[1]:] if out.shape[1] > batch["input_ids"].shape[1] else out
        parsed = [self.traj.parse(row.tolist()) for row in new]
        return [parsed[i * num_samples : (i + 1) * num_samples] for i in range(len(records))]
