"""The transformers code paths (Grounding DINO + SAM, Depth Anything) with tiny random models from configs."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
transformers = pytest.importorskip("transformers")

from egotraj_builders.clip import Clip  # noqa: E402


@pytest.fixture(scope="module")
def tiny_grounded_sam(tmp_path_factory):
    from transformers import (
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessor,
        GroundingDinoProcessor,
        SamConfig,
        SamImageProcessor,
        SamModel,
        SamProcessor,
    )

    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("tiny")
    vocab = {w: i for i, w in enumerate(["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "a", "mug", "cup"])}
    cfg = GroundingDinoConfig(
        d_model=32, encoder_layers=1, decoder_layers=2, encoder_attention_heads=2, decoder_attention_heads=2,
        encoder_ffn_dim=32, decoder_ffn_dim=32, num_queries=10, num_feature_levels=4, encoder_n_points=2,
        decoder_n_points=2, max_text_len=32,
        backbone_config={"model_type": "swin", "embed_dim": 8, "depths": [1, 1, 1, 1], "num_heads": [1, 1, 1, 1],
                         "out_features": ["stage2", "stage3", "stage4"], "image_size": 128, "window_size": 4},
        text_config={"model_type": "bert", "vocab_size": len(vocab), "hidden_size": 32, "num_hidden_layers": 1,
                     "num_attention_heads": 2, "intermediate_size": 32, "max_position_embeddings": 64})
    GroundingDinoForObjectDetection(cfg).save_pretrained(d / "gd")
    GroundingDinoProcessor(image_processor=GroundingDinoImageProcessor(size={"shortest_edge": 128, "longest_edge": 128}),
                           tokenizer=BertTokenizer(vocab=vocab)).save_pretrained(d / "gd")
    scfg = SamConfig(
        vision_config={"hidden_size": 32, "num_hidden_layers": 1, "num_attention_heads": 2, "intermediate_size": 32,
                       "image_size": 64, "patch_size": 16, "output_channels": 16, "global_attn_indexes": [0],
                       "window_size": 0, "mlp_dim": 32, "num_pos_feats": 8},
        prompt_encoder_config={"hidden_size": 16, "image_size": 64, "patch_size": 16, "mask_input_channels": 4},
        mask_decoder_config={"hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2, "mlp_dim": 32,
                             "iou_head_hidden_dim": 16})
    SamModel(scfg).save_pretrained(d / "sam")
    SamProcessor(image_processor=SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64})
                 ).save_pretrained(d / "sam")
    return d


def test_grounded_sam_path_runs_and_picks_by_interaction_box(tiny_grounded_sam):
    from egotraj_builders.stages.grounded_sam import GroundedSamSegmenter
    from egotraj_builders.stages.segment import box_iou

    seg = GroundedSamSegmenter(detector=str(tiny_grounded_sam / "gd"), segmenter=str(tiny_grounded_sam / "sam"),
                               box_threshold=0.0, text_threshold=0.0)
    rgb = (np.random.default_rng(0).random((1, 96, 128, 3)) * 255).astype(np.uint8)
    boxes, scores = seg.detect(rgb[0], "mug")
    assert boxes.shape[1] == 4 and len(boxes) == len(scores) > 0
    target = boxes[-1].tolist()
    clip = Clip.from_frames(rgb, np.eye(3), object_name="mug", interaction_box=tuple(target))
    out = seg.segment(clip)
    assert out.mask.shape == (96, 128) and out.mask.dtype == bool
    assert box_iou(out.box, target) == pytest.approx(1.0)  # the hand-object filter chose that candidate
    assert 0.0 <= out.score <= 1.0


def test_grounded_sam_without_weights_says_what_to_supply():
    from egotraj_builders.stages.grounded_sam import GroundedSamSegmenter

    with pytest.raises(ValueError, match="needs detector=<Grounding DINO"):
        GroundedSamSegmenter()


def test_depth_anything_path_gives_metric_depth_map(tmp_path):
    from egotraj_builders.stages.depth import DepthAnythingDepth
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, DPTImageProcessor

    cfg = DepthAnythingConfig(
        backbone_config={"model_type": "dinov2", "hidden_size": 16, "num_hidden_layers": 2, "num_attention_heads": 2,
                         "intermediate_size": 32, "image_size": 56, "patch_size": 14,
                         "out_features": ["stage1", "stage2"], "reshape_hidden_states": False},
        reassemble_hidden_size=16, neck_hidden_sizes=[8, 16], fusion_hidden_size=8, head_hidden_size=8,
        reassemble_factors=[4, 2],
        depth_estimation_type="metric", max_depth=5)
    DepthAnythingForDepthEstimation(cfg).save_pretrained(tmp_path / "da")
    DPTImageProcessor(size={"height": 56, "width": 56}, keep_aspect_ratio=False, ensure_multiple_of=14
                      ).save_pretrained(tmp_path / "da")
    rgb = (np.random.default_rng(0).random((3, 40, 60, 3)) * 255).astype(np.uint8)
    depth = DepthAnythingDepth(model=str(tmp_path / "da"), batch_size=2).estimate(Clip.from_frames(rgb, np.eye(3)))
    assert depth.shape == (3, 40, 60) and depth.dtype == np.float32
    assert np.nanmax(depth) <= 5.0 + 1e-5
    with pytest.raises(ValueError, match="metric"):
        DepthAnythingDepth()
