"""Open-vocabulary segmentation: Grounding DINO boxes for the object name, SAM masks for each box.

Among the candidates, the paper keeps the one with the highest IoU against the hand-interacted
object box of a hand-object detector; give that box as ``interaction_box`` (``meta.json`` or the
builder's clip). Without it, the detector's most confident box wins. The clip is dropped by
curation when the chosen candidate's detection score is under 0.3 (the paper's threshold).

Users supply the weights (local paths or Hub ids, e.g. ``IDEA-Research/grounding-dino-tiny`` and
``facebook/sam-vit-base``); tests build tiny random models from configs.
"""

from __future__ import annotations

import numpy as np
from egotraj_builders.stages.segment import Segmentation, box_iou


class GroundedSamSegmenter:
    """Grounding DINO boxes for the object's name, a SAM mask for the chosen box.

    Args:
        detector: local path or Hub id of a Grounding DINO checkpoint (``GroundingDinoForObjectDetection``).
        segmenter: local path or Hub id of a SAM checkpoint (``SamModel``).
        box_threshold, text_threshold: Grounding DINO's post-processing thresholds.
        device: torch device.
    """

    def __init__(self, *, detector: str | None = None, segmenter: str | None = None, box_threshold: float = 0.25,
                 text_threshold: float = 0.25, device: str = "cpu"):
        """Check both checkpoints (local transformers directories, or cached Hub ids offline); weights load on use."""
        from egotraj_builders.model_refs import check_checkpoint

        check_checkpoint(detector, "segmentation 'grounded_sam' detector", "set EGOTRAJ_DETECTOR_MODEL to a Grounding "
                         "DINO checkpoint, or segment.params.detector in --backends")
        check_checkpoint(segmenter, "segmentation 'grounded_sam' segmenter", "set EGOTRAJ_SAM_MODEL to a SAM "
                         "checkpoint, or segment.params.segmenter in --backends")
        self.detector_id, self.segmenter_id = detector, segmenter
        self.box_threshold, self.text_threshold, self.device = box_threshold, text_threshold, device
        self._models = None

    def _load(self):
        """Processors and models, loaded once."""
        if self._models is None:
            from transformers import GroundingDinoForObjectDetection, GroundingDinoProcessor, SamModel, SamProcessor

            self._models = (GroundingDinoProcessor.from_pretrained(self.detector_id),
                            GroundingDinoForObjectDetection.from_pretrained(self.detector_id).to(self.device).eval(),
                            SamProcessor.from_pretrained(self.segmenter_id),
                            SamModel.from_pretrained(self.segmenter_id).to(self.device).eval())
        return self._models

    def detect(self, image: np.ndarray, object_name: str) -> tuple[np.ndarray, np.ndarray]:
        """Candidate boxes (K, 4) [x1, y1, x2, y2] pixels and scores (K,) for ``object_name``."""
        import torch

        dproc, det, _, _ = self._load()
        prompt = object_name.strip().lower().rstrip(".") + "."
        inputs = dproc(images=image, text=prompt, return_tensors="pt").to(self.device)
        with torch.no_grad():
            out = det(**inputs)
        res = dproc.post_process_grounded_object_detection(
            out, inputs["input_ids"], threshold=self.box_threshold, text_threshold=self.text_threshold,
            target_sizes=[image.shape[:2]])[0]
        return res["boxes"].cpu().numpy().reshape(-1, 4), res["scores"].cpu().numpy().reshape(-1)

    def masks(self, image: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """(K, H, W) bool SAM masks, one per box prompt."""
        import torch

        _, _, sproc, sam = self._load()
        inputs = sproc(images=image, input_boxes=[boxes.tolist()], return_tensors="pt").to(self.device)
        with torch.no_grad():
            out = sam(**inputs, multimask_output=False)
        m = sproc.image_processor.post_process_masks(out.pred_masks.cpu(), inputs["original_sizes"].cpu(),
                                                     inputs["reshaped_input_sizes"].cpu())[0]
        return m[:, 0].numpy().astype(bool)

    def segment(self, clip, object_name: str | None = None) -> Segmentation:
        """The best candidate's mask: the interaction box's best match, else the most confident detection."""
        name = object_name or clip.object_name
        if not name:
            raise ValueError(f"{clip.root}: segmentation 'grounded_sam' needs the object name (--object)")
        image = clip.rgb[0]
        boxes, scores = self.detect(image, name)
        if not len(boxes):
            return Segmentation(np.zeros(image.shape[:2], bool), 0.0)
        hand_box = clip.interaction_box
        if hand_box is not None:
            best = int(np.argmax([box_iou(b, hand_box) for b in boxes]))
        else:
            best = int(np.argmax(scores))
        mask = self.masks(image, boxes[best : best + 1])[0]
        return Segmentation(mask, float(scores[best]), None, tuple(float(v) for v in boxes[best]))
