"""Segmentation backends: the oracle (given or synthetic mask) and a CPU GrabCut from a box.

A segmenter returns :class:`Segmentation`: the manipulated object's first-frame mask, a confidence
score, and optionally per-frame masks of other moving things (hands) to keep out of registration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Segmentation:
    mask: np.ndarray  # (H, W) bool, first frame
    score: float
    dynamic: np.ndarray | None = None  # (T, H, W) bool: other moving pixels (hands), if known
    box: tuple[float, float, float, float] | None = None


class OracleSegmenter:
    """The clip's ``mask.png`` (or a builder's synthetic ground-truth mask); score 1.

    If the clip carries the synthetic instance maps, the hand's pixels become ``dynamic`` masks.
    """

    def __init__(self):
        pass

    def segment(self, clip, object_name: str | None = None) -> Segmentation:
        mask = clip.extras.get("gt_mask", clip.mask)
        if mask is None:
            raise ValueError(f"{clip.root}: segmentation 'oracle' needs mask.png (or use grounded_sam)")
        return Segmentation(np.asarray(mask, bool), 1.0, clip.extras.get("gt_dynamic"))


class GrabCutSegmenter:
    """OpenCV GrabCut initialised with a box: ``meta.json``'s ``box`` [x1, y1, x2, y2] (pixels).

    The score is the mask's share of the box, capped at 1 (a collapsed cut scores low).
    """

    def __init__(self, *, iterations: int = 4, box: list[float] | None = None):
        self.iterations, self.box = int(iterations), box

    def segment(self, clip, object_name: str | None = None) -> Segmentation:
        import cv2

        box = self.box or clip.meta.get("box") or clip.extras.get("box")
        if box is None:
            raise ValueError(f"{clip.root}: segmentation 'grabcut' needs a box (meta.json 'box': [x1, y1, x2, y2])")
        x1, y1, x2, y2 = (int(round(v)) for v in box)
        img = np.ascontiguousarray(clip.rgb[0][..., ::-1])
        mask = np.zeros(img.shape[:2], np.uint8)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(img, mask, (x1, y1, max(1, x2 - x1), max(1, y2 - y1)), bgd, fgd, self.iterations,
                    cv2.GC_INIT_WITH_RECT)
        m = (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)
        area = max(1, (x2 - x1) * (y2 - y1))
        return Segmentation(m, float(min(1.0, m.sum() / (0.3 * area))), None, (x1, y1, x2, y2))


def box_iou(a, b) -> float:
    """IoU of two [x1, y1, x2, y2] boxes."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0
