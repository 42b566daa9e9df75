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

    A tiny randomly initialised BLIP-2 / LLaVA / Qwen2-VL model and its image processor (CPU; at the
    defaults, < 0.2 M parameters). ``hidden`` and ``layers`` size the language model; ``image_size`` and
    ``vision_hidden`` the BLIP-2 / LLaVA vision tower (patch 8).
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
    from transformers import Qwen2VLConfig, Qwen2VLForConditionalGeneration, Qwen2VLImageProcessor

    cfg = Qwen2VLConfig(vision_config=dict(depth=2, embed_dim=32, hidden_size=32, num_heads=2, patch_size=14,
                                           spatial_merge_size=2, temporal_patch_size=2),
                        text_config=dict(intermediate_size=2 * hidden, num_key_value_heads=1,
                                         rope_parameters={"rope_type": "default", "rope_theta": 1e4,
                                                          "mrope_section": [2, 3, 3]}, **text),
                        image_token_id=ids["<|image_pad|>"], vision_start_token_id=ids["<|vision_start|>"],
                        vision_end_token_id=ids["<|vision_end|>"], video_token_id=ids["<|video_pad|>"])
    return Qwen2VLForConditionalGeneration(cfg), Qwen2VLImageProcessor(min_pixels=56 * 56, max_pixels=56 * 56)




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
