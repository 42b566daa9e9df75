"""Tiny randomly initialised VLMs built from configs, for tests and benchmarks (no weights needed)."""

from __future__ import annotations

SPECIAL = ["<pad>", "<unk>", "<s>", "</s>", "<image>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>",
           "<|video_pad|>"]


def tiny_text_tokenizer(corpus: list[str] | None = None, vocab_size: int = 320):
    """A tiny byte-level BPE tokenizer trained offline.

    A byte-level BPE (``vocab_size`` tokens) trained offline with `tokenizers` on ``corpus`` (default: a
    few trajectory prompts), with the VLM special tokens.
    """
    import tokenizers
    from tokenizers import decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    corpus = corpus or [f"Action description: object {i} moves left right up down\nTrajectory:" for i in range(50)]
    bpe = tokenizers.Tokenizer(models.BPE(unk_token="<unk>"))
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    bpe.train_from_iterator(corpus, trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=SPECIAL,
                                                        initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    return PreTrainedTokenizerFast(tokenizer_object=bpe, bos_token="<s>", eos_token="</s>", unk_token="<unk>",
                                   pad_token="<pad>")


def tiny_vlm(family: str, tok, *, hidden: int = 32, layers: int = 2, seed: int = 0, image_size: int = 32,
             vision_hidden: int = 32):
    """A tiny randomly initialised VLM and its image processor.

    A tiny randomly initialised BLIP-2 / LLaVA / Qwen2-VL / VILA model and its image processor (CPU; at the
    defaults, < 0.2 M parameters). ``hidden`` and ``layers`` size the language model; ``image_size`` and
    ``vision_hidden`` the BLIP-2 / LLaVA / VILA vision tower (patch 8).
    """
    import torch

    torch.manual_seed(seed)
    V = len(tok)
    ids = {t: tok.convert_tokens_to_ids(t) for t in SPECIAL}
    heads = max(2, hidden // 16)  # head dim 16 (Qwen2-VL's mrope sections sum to 8)
    text = dict(vocab_size=V, hidden_size=hidden, num_hidden_layers=layers, num_attention_heads=heads,
                max_position_embeddings=256,
                pad_token_id=ids["<pad>"], bos_token_id=ids["<s>"], eos_token_id=ids["</s>"])
    if family == "blip2":
        from transformers import Blip2Config, Blip2ForConditionalGeneration, BlipImageProcessorPil

        vh = vision_hidden
        cfg = Blip2Config(vision_config=dict(hidden_size=vh, intermediate_size=2 * vh, num_hidden_layers=2,
                                             num_attention_heads=2, image_size=image_size, patch_size=8),
                          qformer_config=dict(hidden_size=vh, intermediate_size=2 * vh, num_hidden_layers=2,
                                              num_attention_heads=2, encoder_hidden_size=vh, vocab_size=V),
                          text_config=dict(model_type="opt", ffn_dim=2 * hidden, word_embed_proj_dim=hidden, **text),
                          num_query_tokens=4, image_token_index=ids["<image>"])
        m = Blip2ForConditionalGeneration(cfg)
        torch.nn.init.normal_(m.query_tokens, std=0.02)  # random init leaves them at zero (huge gradients)
        return m, BlipImageProcessorPil(size={"height": image_size, "width": image_size})
    if family == "vila":
        return _tiny_vila(text, ids["<image>"], hidden, image_size, vision_hidden)
    if family == "llava":
        from transformers import (
            CLIPImageProcessorPil,
            CLIPVisionConfig,
            LlamaConfig,
            LlavaConfig,
            LlavaForConditionalGeneration,
        )

        vc = CLIPVisionConfig(hidden_size=vision_hidden, intermediate_size=2 * vision_hidden, num_hidden_layers=2,
                              num_attention_heads=2, image_size=image_size, patch_size=8)
        tc = LlamaConfig(intermediate_size=2 * hidden, num_key_value_heads=1, **text)
        m = LlavaForConditionalGeneration(LlavaConfig(vision_config=vc, text_config=tc, image_token_id=ids["<image>"],
                                                      vision_feature_layer=-1, vision_feature_select_strategy="default"))
        return m, CLIPImageProcessorPil(size={"shortest_edge": image_size},
                                        crop_size={"height": image_size, "width": image_size})
    return _tiny_qwen2_vl(text, ids, hidden)


def _tiny_qwen2_vl(text: dict, ids: dict, hidden: int):
    """A tiny Qwen2-VL built in memory, and its image processor."""
    from transformers import Qwen2VLConfig, Qwen2VLForConditionalGeneration, Qwen2VLImageProcessor

    cfg = Qwen2VLConfig(vision_config=dict(depth=2, embed_dim=32, hidden_size=hidden, num_heads=2, patch_size=14,
                                           spatial_merge_size=2, temporal_patch_size=2),
                        text_config=dict(intermediate_size=2 * hidden, num_key_value_heads=1,
                                         rope_parameters={"rope_type": "default", "rope_theta": 1e4,
                                                          "mrope_section": [2, 3, 3]}, **text),
                        image_token_id=ids["<|image_pad|>"], vision_start_token_id=ids["<|vision_start|>"],
                        vision_end_token_id=ids["<|vision_end|>"], video_token_id=ids["<|video_pad|>"])
    return Qwen2VLForConditionalGeneration(cfg), Qwen2VLImageProcessor(min_pixels=56 * 56, max_pixels=56 * 56)


def _tiny_vila(text: dict, image_token_id: int, hidden: int, image_size: int, vision_hidden: int):
    """A tiny VILA (SigLIP tower, VILA's projector, LLaMA) built in memory, and its image processor."""
    from egotraj_models.vila import VilaProjector, vila_llava
    from transformers import LlamaConfig, SiglipImageProcessorPil, SiglipVisionConfig

    vc = SiglipVisionConfig(hidden_size=vision_hidden, intermediate_size=2 * vision_hidden, num_hidden_layers=2,
                            num_attention_heads=2, image_size=image_size, patch_size=8)
    tc = LlamaConfig(intermediate_size=2 * hidden, num_key_value_heads=1, **text)
    m = vila_llava(vc, tc, VilaProjector("mlp_downsample", vision_hidden, hidden), image_token_id=image_token_id)
    return m, SiglipImageProcessorPil(size={"height": image_size, "width": image_size})


def tiny_point_lm(tok, *, hidden: int = 32, layers: int = 2, n_groups: int = 8, group_size: int = 16, seed: int = 0):
    """A tiny randomly initialised :class:`PointCloudLM` over an OPT decoder (``<point_patch>`` added to ``tok``)."""
    import torch
    from egotraj_models.pointcloud import POINT_TOKEN, PointCloudLM
    from transformers import OPTConfig, OPTForCausalLM

    if POINT_TOKEN not in tok.get_vocab():
        tok.add_tokens([POINT_TOKEN], special_tokens=True)
    torch.manual_seed(seed)
    cfg = OPTConfig(vocab_size=len(tok), hidden_size=hidden, num_hidden_layers=layers, num_attention_heads=max(2, hidden // 16),
                    ffn_dim=2 * hidden, word_embed_proj_dim=hidden, max_position_embeddings=256,
                    pad_token_id=tok.pad_token_id, bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id)
    return PointCloudLM(OPTForCausalLM(cfg), tok.convert_tokens_to_ids(POINT_TOKEN), n_groups=n_groups,
                        group_size=group_size, width=2 * hidden)


def write_tiny_vila_release(path, tok, *, hidden: int = 32, image_size: int = 40, vision_hidden: int = 32,
                            seed: int = 0):
    """Write a tiny random model in a VILA 1.5 release's layout (``llm/``, ``vision_tower/``, ``mm_projector/``).

    The LLM (LLaMA) with ``tok``, the SigLIP vision tower with its image processor, and an ``mlp_downsample``
    projector saved under VILA's own parameter names, as :func:`egotraj_models.vila.load_vila_release` reads
    a real release. ``image_size`` 40 at patch 8 gives an odd 5 x 5 grid (as SigLIP-384's 27 x 27).
    """
    import json
    from pathlib import Path

    import torch
    from egotraj_models.vila import VilaProjector
    from safetensors.torch import save_file
    from transformers import (
        LlamaConfig,
        LlamaForCausalLM,
        SiglipImageProcessorPil,
        SiglipVisionConfig,
        SiglipVisionModel,
    )

    torch.manual_seed(seed)
    p = Path(path)
    ids = {t: tok.convert_tokens_to_ids(t) for t in ("<pad>", "<s>", "</s>")}
    llm = LlamaForCausalLM(LlamaConfig(vocab_size=len(tok), hidden_size=hidden, num_hidden_layers=2,
                                       num_attention_heads=2, num_key_value_heads=1, intermediate_size=2 * hidden,
                                       max_position_embeddings=256, pad_token_id=ids["<pad>"],
                                       bos_token_id=ids["<s>"], eos_token_id=ids["</s>"]))
    llm.save_pretrained(p / "llm")
    tok.save_pretrained(p / "llm")
    vision = SiglipVisionModel(SiglipVisionConfig(hidden_size=vision_hidden, intermediate_size=2 * vision_hidden,
                                                  num_hidden_layers=2, num_attention_heads=2, image_size=image_size,
                                                  patch_size=8))
    vision.save_pretrained(p / "vision_tower")
    SiglipImageProcessorPil(size={"height": image_size, "width": image_size}).save_pretrained(p / "vision_tower")
    proj = VilaProjector("mlp_downsample", vision_hidden, hidden)
    for prm in proj.parameters():
        torch.nn.init.normal_(prm, std=0.2)
    (p / "mm_projector").mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in proj.state_dict().items()}, p / "mm_projector" / "model.safetensors")
    (p / "mm_projector" / "config.json").write_text(json.dumps({"model_type": "v2l_projector",
                                                                "mm_projector_type": "mlp_downsample"}))
    (p / "config.json").write_text(json.dumps({"model_type": "llava_llama", "architectures": ["LlavaLlamaModel"],
                                               "mm_vision_select_layer": -2, "mm_vision_select_feature": "cls_patch",
                                               "mm_projector_type": "mlp_downsample"}))
    return p
