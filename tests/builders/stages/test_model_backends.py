"""The transformers code paths (Grounding DINO + SAM, Depth Anything) with tiny random models from configs."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
transformers = pytest.importorskip("transformers")

from egotraj_builders.clip import Clip  # noqa: E402


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from egotraj_builders.tiny import save_tiny_checkpoints

    return save_tiny_checkpoints(tmp_path_factory.mktemp("tiny"))


def test_grounded_sam_path_runs_and_picks_by_interaction_box(tiny):
    from egotraj_builders.stages.grounded_sam import GroundedSamSegmenter
    from egotraj_builders.stages.segment import box_iou

    seg = GroundedSamSegmenter(detector=tiny["EGOTRAJ_DETECTOR_MODEL"], segmenter=tiny["EGOTRAJ_SAM_MODEL"],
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


def test_model_backends_check_their_checkpoints_first(tmp_path, monkeypatch):
    from egotraj_builders.stages.depth import DepthAnythingDepth
    from egotraj_builders.stages.grounded_sam import GroundedSamSegmenter

    with pytest.raises(ValueError, match="detector is not set: set EGOTRAJ_DETECTOR_MODEL"):
        GroundedSamSegmenter()
    with pytest.raises(ValueError, match="model is not set: set EGOTRAJ_DEPTH_MODEL to a metric"):
        DepthAnythingDepth()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"a directory without config\.json"):
        DepthAnythingDepth(model=str(tmp_path / "empty"))
    with pytest.raises(ValueError, match="no such directory, and not a Hub id"):
        DepthAnythingDepth(model=str(tmp_path / "nope"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(ValueError, match="not in the local Hugging Face cache and HF_HUB_OFFLINE=1"):
        DepthAnythingDepth(model="someone/not-downloaded-depth")


def test_depth_anything_path_gives_metric_depth_map(tiny):
    from egotraj_builders.stages.depth import DepthAnythingDepth

    rgb = (np.random.default_rng(0).random((3, 40, 60, 3)) * 255).astype(np.uint8)
    depth = DepthAnythingDepth(model=tiny["EGOTRAJ_DEPTH_MODEL"], batch_size=2).estimate(Clip.from_frames(rgb, np.eye(3)))
    assert depth.shape == (3, 40, 60) and depth.dtype == np.float32
    assert np.nanmax(depth) <= 5.0 + 1e-5 and np.nanmin(depth) > 0
