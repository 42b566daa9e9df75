"""Depth error models for the oracle depth backend: exact, or monocular-like.

Real monocular estimators err in a spatially (and temporally) correlated way, not as white noise:
a smooth scale error over the image, small per-pixel noise, holes, and "flying pixels" smeared
between foreground and background at depth edges. :class:`MonocularDepthNoise` models those four,
with one ``level`` (0.02 = 2 % scale error, the benchmark's setting).
"""

from __future__ import annotations

import numpy as np


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], cells: int = 5) -> np.ndarray:
    """Unit-variance smooth random field: coarse Gaussian noise upsampled bicubically."""
    import cv2

    coarse = rng.normal(size=(cells, cells)).astype(np.float32)
    f = cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return (f - f.mean()) / (f.std() + 1e-9)


class MonocularDepthNoise:
    """Correlated depth error of a monocular estimator, deterministic for ``(seed, frame)``.

    Args:
        level: relative scale error (standard deviation of the smooth field); 0 returns depth unchanged.
        shape: (H, W) of the depth maps.
        seed: clip seed; the error field drifts slowly from frame to frame (a new key field every
            ``drift_frames`` frames, interpolated), as an estimator's error does over a video.
    """

    def __init__(self, level: float, shape: tuple[int, int], seed: int, *, drift_frames: int = 30):
        if level < 0:
            raise ValueError(f"noise level must be >= 0, got {level}")
        self.level, self.shape, self.seed, self.drift = float(level), tuple(shape), int(seed), int(drift_frames)
        rng = np.random.default_rng([self.seed, 0])
        self._base = _smooth_field(rng, self.shape) + rng.normal()  # + a global scale error
        self._keys: dict[int, np.ndarray] = {}

    def _key(self, k: int) -> np.ndarray:
        if k not in self._keys:
            self._keys[k] = _smooth_field(np.random.default_rng([self.seed, 1, k]), self.shape)
        return self._keys[k]

    def scale_field(self, frame: int) -> np.ndarray:
        """The multiplicative depth-scale field (H, W) of video frame ``frame``."""
        k, r = divmod(frame, self.drift)
        a = r / self.drift
        drift = (1 - a) * self._key(k) + a * self._key(k + 1)
        return 1.0 + self.level * (0.8 * self._base + 0.3 * drift)

    def apply(self, depth: np.ndarray, frame: int) -> np.ndarray:
        """Noisy copy of ``depth`` (metres, 0 = none) for video frame ``frame``; 0 marks holes."""
        import cv2

        d = np.asarray(depth, dtype=np.float32)
        if self.level == 0:
            return d.copy()
        rng = np.random.default_rng([self.seed, 2, frame])
        valid = d > 0
        out = d * self.scale_field(frame).astype(np.float32)
        out *= 1.0 + 0.25 * self.level * rng.normal(size=d.shape).astype(np.float32)
        # flying pixels: at depth discontinuities, values smeared between the two sides
        k = np.ones((3, 3), np.uint8)
        hi = cv2.dilate(np.where(valid, d, 0), k)
        lo = cv2.erode(np.where(valid, d, np.inf).astype(np.float32), k)
        edge = valid & (hi - lo > 0.03) & (rng.random(d.shape) < 0.5)
        mix = rng.random(d.shape).astype(np.float32)
        out[edge] = (lo + mix * (hi - lo))[edge] * self.scale_field(frame)[edge]
        # holes: blobs covering about `level` of the image
        blobs = _smooth_field(rng, d.shape, cells=24)
        holes = blobs > np.quantile(blobs, 1.0 - min(0.5, self.level))
        out[holes | ~valid] = 0.0
        return out
