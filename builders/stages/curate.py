"""Curation (paper appendix): decide whether a clip's trajectory is kept, and say why not.

Drops non-rigid objects, low segmentation confidence, objects out of frame in the observation, too
few tracked points, and failed registration. Each drop names its stage and reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Drop:
    stage: str
    reason: str


def out_of_frame(mask: np.ndarray, margin: int = 1) -> bool:
    """True when the object mask touches the image border (the object is cut off in the observation)."""
    m = np.asarray(mask, bool)
    return bool(m[:margin].any() or m[-margin:].any() or m[:, :margin].any() or m[:, -margin:].any())


def check(*, is_rigid: bool | None, seg_score: float, mask: np.ndarray, track_kept: np.ndarray,
          n_points: int, reg_fitness: np.ndarray, cfg) -> Drop | None:
    """The first failed check as a :class:`Drop`, or None if the clip is kept."""
    if is_rigid is False:
        return Drop("rigidity", "the manipulated object is not rigid")
    if seg_score < cfg.min_seg_score:
        return Drop("segment", f"segmentation confidence {seg_score:.2f} < {cfg.min_seg_score}")
    if out_of_frame(mask):
        return Drop("segment", "object is out of frame in the observation (mask touches the border)")
    if n_points < cfg.min_points:
        return Drop("track", f"only {n_points} tracked points with depth (< {cfg.min_points})")
    if len(track_kept) and float(np.min(track_kept)) < cfg.min_track_fraction:
        return Drop("track", f"only {100 * float(np.min(track_kept)):.0f}% of the points survive "
                             f"(< {100 * cfg.min_track_fraction:.0f}%)")
    bad = np.flatnonzero(np.asarray(reg_fitness) < cfg.min_reg_fitness)
    if bad.size:
        return Drop("camera", f"registration failed at step {int(bad[0])} (fitness "
                              f"{float(reg_fitness[bad[0]]):.2f} < {cfg.min_reg_fitness})")
    return None
