"""Tiny randomly initialised VLMs built from configs, for tests and benchmarks (no weights needed)."""

from __future__ import annotations

SPECIAL = ["<pad>", "<unk>", "<s>", "</s>", "<image>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>",
           "<|video_pad|>"]


def tiny_text_tokenizer():
    """A byte-level BPE (320 tokens) trained offline with `tokenizers`, with the VLM special tokens."""
    import tokenizers
    from tokenizers import decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    corpus = [f"Action description: object {i} moves left right up down\nTrajectory:" for i in range(50)]
    bpe = tokenizers.Tokenizer(models.BPE(unk_token="<unk>"))
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    bpe.train_from_iterator(corpus, trainers.BpeTrainer(vocab_size=320, special_tokens=SPECIAL,
                                                        initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    return PreTrainedTokenizerFast(tokenizer_object=bpe, bos_token="<s>", eos_token="</s>", unk_token="<unk>",
                                   pad_token="<pad>")


def tiny_vlm(family: str, tok):
    """A tiny randomly initialised BLIP-2 / LLaVA / Qwen2-VL model and its image processor (CPU, < 0.2 M params)."""
    import torch

    torch.manual_seed(0)
    V = len(tok)
    ids = {t: tok.convert_tokens_to_ids(t) for t in SPECIAL}
    text = dict(vocab_size=V, hidden_size=32, num_hidden_layers=2, num_attention_heads=2, max_position_embeddings=256,
                pad_token_id=ids["<pad>"], bos_token_id=ids["<s>"], eos_token_id=ids["</s>"])
    if family == "blip2":
        from transformers import Blip2Config, Blip2ForConditionalGeneration, BlipImageProcessorPil

        cfg = Blip2Config(vision_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                                             num_attention_heads=2, image_size=32, patch_size=8),
                          qformer_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                                              num_attention_heads=2, encoder_hidden_size=32, vocab_size=V),
                          text_config=dict(model_type="opt", ffn_dim=64, word_embed_proj_dim=32, **text),
                          num_query_tokens=4, image_token_index=ids["<image>"])
        m = Blip2ForConditionalGeneration(cfg)
        torch.nn.init.normal_(m.query_tokens, std=0.02)  # random init leaves them at zero (huge gradients)
        return m, BlipImageProcessorPil(size={"height": 32, "width": 32})
    if family == "llava":
        from transformers import (
            CLIPImageProcessorPil,
            CLIPVisionConfig,
            LlamaConfig,
            LlavaConfig,
            LlavaForConditionalGeneration,
        )

        vc = CLIPVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                              image_size=32, patch_size=8)
        tc = LlamaConfig(intermediate_size=64, num_key_value_heads=1, **text)
        m = LlavaForConditionalGeneration(LlavaConfig(vision_config=vc, text_config=tc, image_token_id=ids["<image>"],
                                                      vision_feature_layer=-1, vision_feature_select_strategy="default"))
        return m, CLIPImageProcessorPil(size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32})
    from transformers import Qwen2VLConfig, Qwen2VLForConditionalGeneration, Qwen2VLImageProcessor

    cfg = Qwen2VLConfig(vision_config=dict(depth=2, embed_dim=32, hidden_size=32, num_heads=2, patch_size=14,
                                           spatial_merge_size=2, temporal_patch_size=2),
                        text_config=dict(intermediate_size=64, num_key_value_heads=1,
                                         rope_parameters={"rope_type": "default", "rope_theta": 1e4,
                                                          "mrope_section": [2, 3, 3]}, **text),
                        image_token_id=ids["<|image_pad|>"], vision_start_token_id=ids["<|vision_start|>"],
                        vision_end_token_id=ids["<|vision_end|>"], video_token_id=ids["<|video_pad|>"])
    return Qwen2VLForConditionalGeneration(cfg), Qwen2VLImageProcessor(min_pixels=56 * 56, max_pixels=56 * 56)


