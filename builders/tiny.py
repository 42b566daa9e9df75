"""Tiny random checkpoints of the model backends' transformers classes, built from configs (no download).

They test the wiring of the real code paths (processors, post-processing, the build's model defaults), not
accuracy: ``save_tiny_checkpoints(dir)`` writes ``dir/gdino``, ``dir/sam`` and ``dir/depth`` in the layout
``from_pretrained`` reads, to pass as ``EGOTRAJ_DETECTOR_MODEL``, ``EGOTRAJ_SAM_MODEL`` and
``EGOTRAJ_DEPTH_MODEL``.
"""

from __future__ import annotations

from pathlib import Path

WORDS = ("[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "a", "the", "mug", "cup", "bottle", "box", "bowl",
         "spoon", "knife", "can", "lid", "container", "flask", "jar")


def save_grounding_dino(out: Path, seed: int = 0) -> Path:
    """A ~0.4 M-parameter ``GroundingDinoForObjectDetection`` with its processor (128-pixel input)."""
    import torch
    from transformers import (
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessor,
        GroundingDinoProcessor,
    )

    torch.manual_seed(seed)
    vocab = {w: i for i, w in enumerate(WORDS)}
    cfg = GroundingDinoConfig(
        d_model=32, encoder_layers=1, decoder_layers=2, encoder_attention_heads=2, decoder_attention_heads=2,
        encoder_ffn_dim=32, decoder_ffn_dim=32, num_queries=10, num_feature_levels=4, encoder_n_points=2,
        decoder_n_points=2, max_text_len=32,
        backbone_config={"model_type": "swin", "embed_dim": 8, "depths": [1, 1, 1, 1], "num_heads": [1, 1, 1, 1],
                         "out_features": ["stage2", "stage3", "stage4"], "image_size": 128, "window_size": 4},
        text_config={"model_type": "bert", "vocab_size": len(vocab), "hidden_size": 32, "num_hidden_layers": 1,
                     "num_attention_heads": 2, "intermediate_size": 32, "max_position_embeddings": 64})
    GroundingDinoForObjectDetection(cfg).save_pretrained(out)
    GroundingDinoProcessor(image_processor=GroundingDinoImageProcessor(size={"shortest_edge": 128, "longest_edge": 128}),
                           tokenizer=BertTokenizer(vocab=vocab)).save_pretrained(out)
    return out


def save_sam(out: Path, seed: int = 0) -> Path:
    """A tiny ``SamModel`` with its processor (64-pixel input)."""
    import torch
    from transformers import SamConfig, SamImageProcessor, SamModel, SamProcessor

    torch.manual_seed(seed)
    cfg = SamConfig(
        vision_config={"hidden_size": 32, "num_hidden_layers": 1, "num_attention_heads": 2, "intermediate_size": 32,
                       "image_size": 64, "patch_size": 16, "output_channels": 16, "global_attn_indexes": [0],
                       "window_size": 0, "mlp_dim": 32, "num_pos_feats": 8},
        prompt_encoder_config={"hidden_size": 16, "image_size": 64, "patch_size": 16, "mask_input_channels": 4},
        mask_decoder_config={"hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2, "mlp_dim": 32,
                             "iou_head_hidden_dim": 16})
    SamModel(cfg).save_pretrained(out)
    SamProcessor(image_processor=SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64})
                 ).save_pretrained(out)
    return out


def save_depth_anything(out: Path, seed: int = 0, max_depth: int = 5) -> Path:
    """A tiny metric ``DepthAnythingForDepthEstimation`` with its processor (56-pixel input)."""
    import torch
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, DPTImageProcessor

    torch.manual_seed(seed)
    cfg = DepthAnythingConfig(
        backbone_config={"model_type": "dinov2", "hidden_size": 16, "num_hidden_layers": 2, "num_attention_heads": 2,
                         "intermediate_size": 32, "image_size": 56, "patch_size": 14,
                         "out_features": ["stage1", "stage2"], "reshape_hidden_states": False},
        reassemble_hidden_size=16, neck_hidden_sizes=[8, 16], fusion_hidden_size=8, head_hidden_size=8,
        reassemble_factors=[4, 2], depth_estimation_type="metric", max_depth=max_depth)
    DepthAnythingForDepthEstimation(cfg).save_pretrained(out)
    DPTImageProcessor(size={"height": 56, "width": 56}, keep_aspect_ratio=False, ensure_multiple_of=14
                      ).save_pretrained(out)
    return out


def save_tiny_checkpoints(root: str | Path) -> dict[str, str]:
    """Write the three tiny checkpoints under ``root``; return ``{environment variable: path}``."""
    root = Path(root)
    return {"EGOTRAJ_DETECTOR_MODEL": str(save_grounding_dino(root / "gdino")),
            "EGOTRAJ_SAM_MODEL": str(save_sam(root / "sam")),
            "EGOTRAJ_DEPTH_MODEL": str(save_depth_anything(root / "depth"))}
