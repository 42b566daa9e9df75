"""VILA (Tab. 3, VILA 3B / 8B, image or image + depth) on transformers' LLaVA classes.

A VILA 1.5 release (``Efficient-Large-Model/VILA1.5-3b``) is a LLaVA-style model saved in three folders:
``llm/`` (a LLaMA causal LM and its tokenizer), ``vision_tower/`` (a SigLIP vision model and its image
processor) and ``mm_projector/`` (VILA's ``mlp_downsample`` projector: 2 x 2 neighbouring patch tokens
concatenated, LayerNorm, Linear, GELU, Linear). VILA's own repository loads it with custom code; here
:func:`load_vila_release` assembles the three into a ``LlavaForConditionalGeneration`` whose projector is
:class:`VilaProjector` (VILA's weights as they are), so transformers' generation, Trainer and peft work on
it unchanged. A fine-tuned model saves as a LLaVA checkpoint plus ``vila_projector.json``;
:func:`load_vila_checkpoint` puts the projector back.

VILA reads several images in one prompt (interleaved image-text pretraining): with ``depth`` the adapter
puts the first frame and the depth map as two images in the prompt, both through the one vision tower,
which is how VILA takes the paper's depth input without a second encoder.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

MARKER = "vila_projector.json"
IMAGE_TOKEN = "<image>"


class _DownSample(nn.Module):
    """(B, N, C) square grids of tokens -> (B, ceil(h/2) ceil(w/2), 4C): each 2 x 2 block concatenated.

    Odd sides are padded with a zero row / column first (SigLIP-384's 27 x 27 grid -> 14 x 14). The order is
    VILA's: merged tokens run over row blocks within each column block; a block's four patches row by row.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The merged tokens."""
        n, tokens, c = x.shape
        h = int(round(tokens**0.5))
        if h * h != tokens:
            raise ValueError(f"VILA's projector needs a square token grid, got {tokens} tokens")
        x = x.reshape(n, h, h, c)
        if h % 2:
            x = torch.cat([x, x.new_zeros(n, 1, h, c)], 1)
            x = torch.cat([x, x.new_zeros(n, h + 1, 1, c)], 2)
            h += 1
        x = x.reshape(n, h, h // 2, 2 * c).permute(0, 2, 1, 3).reshape(n, h // 2, h // 2, 4 * c)
        return x.reshape(n, -1, 4 * c)


class VilaProjector(nn.Module):
    """VILA's vision-to-language projector, its parameter names VILA's own (``layers.<i>.*``).

    Args:
        kind: ``mlp_downsample`` (VILA 1.5) or ``mlp2x_gelu`` (LLaVA 1.5's, no downsampling).
        vision_hidden: the vision tower's width. hidden: the LLM's width.
    """

    def __init__(self, kind: str, vision_hidden: int, hidden: int):
        """Build the layers."""
        super().__init__()
        self.kind, self.vision_hidden, self.hidden = kind, vision_hidden, hidden
        if kind == "mlp_downsample":
            self.layers = nn.Sequential(_DownSample(), nn.LayerNorm(4 * vision_hidden),
                                        nn.Linear(4 * vision_hidden, hidden), nn.GELU(), nn.Linear(hidden, hidden))
        elif kind == "mlp2x_gelu":
            self.layers = nn.Sequential(nn.Linear(vision_hidden, hidden), nn.GELU(), nn.Linear(hidden, hidden))
        else:
            raise ValueError(f"unsupported VILA projector {kind!r}; supported: mlp_downsample, mlp2x_gelu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, vision_hidden) patch features -> (B, N', hidden) LLM tokens."""
        return self.layers(x)

    def tokens_per_image(self, grid: int) -> int:
        """LLM tokens one image of ``grid`` x ``grid`` patches becomes."""
        return ((grid + 1) // 2) ** 2 if self.kind == "mlp_downsample" else grid**2

    def spec(self) -> dict:
        """What :func:`load_vila_checkpoint` needs to rebuild it."""
        return {"mm_projector_type": self.kind, "mm_hidden_size": self.vision_hidden, "hidden_size": self.hidden}


def is_vila(model) -> bool:
    """Whether ``model`` is a LLaVA model carrying :class:`VilaProjector`."""
    return isinstance(getattr(getattr(model, "model", None), "multi_modal_projector", None), VilaProjector)


def vila_llava(vision_config, text_config, projector: VilaProjector, *, image_token_id: int,
               select_layer: int = -2, device: str | None = None):
    """A ``LlavaForConditionalGeneration`` of these configs with ``projector`` as its projector.

    ``device="meta"`` builds the vision tower and LLM without allocating them (the caller assigns real ones).
    """
    from transformers import LlavaConfig, LlavaForConditionalGeneration

    cfg = LlavaConfig(vision_config=vision_config.to_dict(), text_config=text_config.to_dict(),
                      image_token_id=image_token_id, vision_feature_layer=select_layer,
                      vision_feature_select_strategy="full")  # SigLIP has no CLS token to drop
    cfg.vision_config.model_type, cfg.text_config.model_type = vision_config.model_type, text_config.model_type
    if device == "meta":
        with torch.device("meta"):
            model = LlavaForConditionalGeneration(cfg)
    else:
        model = LlavaForConditionalGeneration(cfg)
    model.model.multi_modal_projector = projector
    return model


def _with_image_token(tok):
    """``tok`` with ``<image>`` (VILA marks images by a negative index, not a token) and a pad token."""
    if IMAGE_TOKEN not in tok.get_vocab():
        tok.add_tokens([IMAGE_TOKEN], special_tokens=True)
    if tok.pad_token is None:
        tok.pad_token = tok.unk_token or tok.eos_token
    return tok


def is_vila_release(path: str | Path) -> bool:
    """Whether ``path`` is a local VILA release directory (``llm/``, ``vision_tower/``, ``mm_projector/``)."""
    p = Path(path)
    return all((p / d / "config.json").exists() for d in ("llm", "vision_tower", "mm_projector"))


def load_vila_release(path: str | Path):
    """(model, tokenizer, image processor) of a VILA release directory, as a LLaVA model with VILA's projector."""
    from safetensors.torch import load_file
    from transformers import AutoModel, AutoModelForCausalLM, AutoTokenizer

    p = Path(path)
    top = json.loads((p / "config.json").read_text()) if (p / "config.json").exists() else {}
    llm = AutoModelForCausalLM.from_pretrained(p / "llm")
    vision = AutoModel.from_pretrained(p / "vision_tower")
    proj_cfg = json.loads((p / "mm_projector" / "config.json").read_text())
    kind = proj_cfg.get("mm_projector_type") or top.get("mm_projector_type", "mlp_downsample")
    projector = VilaProjector(kind, vision.config.hidden_size, llm.config.hidden_size)
    try:
        projector.load_state_dict(load_file(p / "mm_projector" / "model.safetensors"))
    except (RuntimeError, FileNotFoundError) as e:
        raise ValueError(f"{p / 'mm_projector'}: not a {kind} projector from {vision.config.hidden_size} to "
                         f"{llm.config.hidden_size}: {e}") from e
    tok = _with_image_token(AutoTokenizer.from_pretrained(p / "llm"))
    model = vila_llava(vision.config, llm.config, projector, image_token_id=tok.convert_tokens_to_ids(IMAGE_TOKEN),
                       select_layer=int(top.get("mm_vision_select_layer", -2)), device="meta")
    model.model.vision_tower, model.model.language_model, model.lm_head = vision, llm.model, llm.lm_head
    return model, tok, _image_processor(p / "vision_tower", vision.config.image_size)


def _image_processor(path: Path, size: int):
    """The tower's own image processor, or SigLIP's (resize to ``size``², mean = std = 0.5) where none is saved."""
    from transformers import AutoImageProcessor, SiglipImageProcessorPil

    if (path / "preprocessor_config.json").exists():
        return AutoImageProcessor.from_pretrained(path)
    return SiglipImageProcessorPil(size={"height": size, "width": size})


def save_projector_spec(model, out: Path) -> None:
    """Write ``vila_projector.json`` beside a saved checkpoint of a VILA model."""
    (Path(out) / MARKER).write_text(json.dumps(model.model.multi_modal_projector.spec()))


def projector_tensors(state: dict) -> dict:
    """The projector's tensors of a saved LLaVA state dict, by the projector's own names.

    transformers writes them as ``multi_modal_projector.*`` (its legacy checkpoint names) or
    ``model.multi_modal_projector.*`` (the module path); both are read.
    """
    out = {}
    for prefix in ("multi_modal_projector.", "model.multi_modal_projector."):
        out.update({k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)})
    return out


def load_vila_checkpoint(path: str | Path):
    """A fine-tuned VILA checkpoint (a LLaVA checkpoint with ``vila_projector.json``): the model, projector back.

    transformers loads it as LLaVA (and reports the projector's weights as unexpected); VILA's projector is
    then rebuilt from the spec and loaded from the checkpoint's own tensors.
    """
    from egotraj_models.vlm_train import _saved_tensors
    from transformers import AutoImageProcessor, AutoTokenizer, LlavaForConditionalGeneration
    from transformers.utils import logging

    p = Path(path)
    spec = json.loads((p / MARKER).read_text())
    projector = VilaProjector(spec["mm_projector_type"], spec["mm_hidden_size"], spec["hidden_size"])
    saved = projector_tensors(_saved_tensors(p, ""))
    try:
        projector.load_state_dict(saved)
    except RuntimeError as e:
        raise ValueError(f"{p}: the checkpoint's projector is not the {spec['mm_projector_type']} of {MARKER}: "
                         f"{e}") from e
    level = logging.get_verbosity()
    logging.set_verbosity_error()  # the LLaVA projector it does not use is reported as not loaded
    try:
        model = LlavaForConditionalGeneration.from_pretrained(p)
    finally:
        logging.set_verbosity(level)
    model.model.multi_modal_projector = projector.to(model.dtype)
    return model, AutoTokenizer.from_pretrained(p), AutoImageProcessor.from_pretrained(p)
