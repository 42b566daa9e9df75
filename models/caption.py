r"""Captioning with trajectories (the paper's §5.3, Tab. 7).

The action description from the visual input, with or without the object's trajectory as trajectory tokens in
the prompt.

The same adapter as trajectory generation, the other way round: the sequence is
``[image placeholders] Trajectory: <traj_begin> T×6 bins <traj_end>\nAction description: <description> EOS``
(without the trajectory: ``[image placeholders] Action description: <description> EOS``), the loss is on
the description and EOS only, and generation cannot emit trajectory tokens. The target is the
normalised description (``"picks up the mug from the table"``: no ``"C "``, no final period). The
trajectory is the sample's own (positions in metres and rotations in first-frame camera coordinates),
tokenised with the fitted 256-bin tokenizer.
"""

from __future__ import annotations

from egotraj_models.adapter import TrajectoryVLM

from egotraj_data.text import normalize_description

TRAJ_PREFIX = "Trajectory:"
CAPTION_PREFIX = "\nAction description:"


def reference(record: dict) -> str:
    """The normalised description a captioner is trained on and scored against."""
    return record.get("action_normalized") or normalize_description(record.get("action_description", ""))


class CaptionVLM(TrajectoryVLM):
    """A VLM (BLIP-2, LLaVA-style, Qwen2-VL-style) that writes the action description.

    Args (besides :class:`TrajectoryVLM`'s):
        with_trajectory: put the trajectory's tokens in the prompt (Tab. 7's ✓ rows).
        max_new_tokens: generation budget for a description.
    """

    def __init__(self, *args, with_trajectory: bool = True, max_new_tokens: int = 32, **kw):
        super().__init__(*args, **kw)
        self.with_trajectory, self.max_new_tokens = with_trajectory, max_new_tokens

    def _text(self, s: str) -> list[int]:
        return self.tokenizer.encode(s, add_special_tokens=False)

    def prompt_ids(self, record: dict) -> list[int]:
        """Token ids of the prompt: the trajectory's tokens (``with_trajectory``) and the caption prefix."""
        ids: list[int] = []
        if self.with_trajectory:
            ids += self._text(TRAJ_PREFIX) + self.traj.to_vocab_ids(self.trajectory_6d(record))
        return ids + self._text(CAPTION_PREFIX.lstrip("\n") if not ids else CAPTION_PREFIX)

    def target_ids(self, record: dict) -> list[int]:
        """Token ids of the target: the reference description and EOS."""
        return self._text(" " + reference(record)) + [self.tokenizer.eos_token_id]

    def captions(self, records: list[dict], *, batch_size: int = 16, max_new_tokens: int | None = None,
                 progress: bool = False) -> list[str]:
        """Greedy descriptions, one per record (trajectory tokens suppressed); ``progress``: a tqdm bar."""
        import torch
        from tqdm.auto import tqdm

        ids = self.vocab["bins"].tolist() + [self.vocab[k] for k in ("begin", "end", "sep") if self.vocab.get(k) is not None]
        self.model.eval()
        out: list[str] = []
        for i in tqdm(range(0, len(records), batch_size), desc="captioning", unit="batch", disable=not progress):
            batch = self.on_device(self.collate(records[i : i + batch_size], with_target=False, pad_left=True))
            with torch.no_grad():
                gen = self.model.generate(**batch, max_new_tokens=max_new_tokens or self.max_new_tokens,
                                          do_sample=False, suppress_tokens=ids,
                                          pad_token_id=self.tokenizer.pad_token_id,
                                          eos_token_id=self.tokenizer.eos_token_id)
            new = gen[:, batch["input_ids"].shape[1] :]  # every family returns the prompt ids first
            out += [s.strip() for s in self.tokenizer.batch_decode(new, skip_special_tokens=True)]
        return out


def evaluate_captioners(model_dirs: list[str], records: list[dict], *, with_trajectory: bool | None = None,
                        impl: str = "auto", glove=None, batch_size: int = 16, progress: bool = False) -> dict:
    """Tab. 7 over ``records``: each model's descriptions scored against the references.

    ``with_trajectory=None`` evaluates each model as it was trained; True/False overrides the prompt
    (a model trained with trajectories, evaluated without them, shows how much it relies on them).
    Returns ``{"rows": [...], "predictions": {model: [...]}}`` with scores as fractions.
    """
    from pathlib import Path

    from egotraj_models.caption_metrics import GloVe, caption_scores, table7_row
    from egotraj_models.vlm_train import load_trained

    glove = glove if glove is not None else GloVe()
    refs = [reference(r) for r in records]
    rows, preds = [], {}
    for d in model_dirs:
        over = {} if with_trajectory is None else {"with_trajectory": with_trajectory}
        vlm = load_trained(d, **over)
        if not isinstance(vlm, CaptionVLM):
            raise ValueError(f"{d}: a trajectory-generation model; train one with task: caption")
        hyps = vlm.captions(records, batch_size=batch_size, progress=progress)
        scores = caption_scores(hyps, refs, impl=impl, glove=glove)
        name = Path(d).name
        rows.append(table7_row(name, vlm.with_trajectory, scores))
        preds[name] = [{"key": r.get("key"), "reference": ref, "generated": h, "with_trajectory": vlm.with_trajectory}
                       for r, ref, h in zip(records, refs, hyps, strict=True)]
    return {"rows": rows, "predictions": preds, "n": len(records)}
