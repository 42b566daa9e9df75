"""Depth error models for the oracle depth backend: exact, or monocular-like.

Real monocular estimators err in a spatially (and temporally) correlated way, not as white noise:
a smooth scale error over the image, small per-pixel noise, holes, and "flying pixels" smeared
between foreground and background at depth edges. :class:`MonocularDepthNoise` models those four,
with one ``level`` (0.02 = 2 % scale error, the benchmark's setting).

Two families share that structure with different statistics (:data:`NOISE_FAMILIES`): ``tuning``, the one
every method choice of this project was made on, and ``heldout``, which no method choice may look at (other
scale-field frequencies, a depth-dependent scale term, other hole and flying-pixel rates; see
``benchmarks/extraction_accuracy.py --protocol heldout``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoiseFamily:
    """Statistics of one depth-error family; fractions and pixel counts as named, scale terms per ``level``.

    Attributes:
        base_cells, drift_cells: grid cells of the static and the drifting smooth scale field (higher = finer).
        base_weight, drift_weight: their weights in the scale error; ``global_scale`` that of a per-clip offset.
        depth_slope: scale error per metre of depth beyond 0.5 m (estimators err more far away), per level.
        pixel: white per-pixel noise, in units of ``level``.
        edge_jump, edge_rate: depth step (m) that counts as an edge, and the share of edge pixels smeared.
        hole_cells, hole_rate: blob size of the holes and the share of the image they cover, per level.
    """

    base_cells: int = 5
    drift_cells: int = 5
    base_weight: float = 0.8
    drift_weight: float = 0.3
    global_scale: float = 1.0
    depth_slope: float = 0.0
    pixel: float = 0.25
    edge_jump: float = 0.03
    edge_rate: float = 0.5
    hole_cells: int = 24
    hole_rate: float = 1.0


#: ``tuning``: what this project's methods were chosen on; ``heldout``: for held-out reporting only
NOISE_FAMILIES = {
    "tuning": NoiseFamily(),
    "heldout": NoiseFamily(base_cells=3, drift_cells=9, base_weight=0.6, drift_weight=0.5, global_scale=0.8,
                           depth_slope=1.5, pixel=0.4, edge_jump=0.02, edge_rate=0.8, hole_cells=40, hole_rate=0.6),
}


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
        family: a :data:`NOISE_FAMILIES` name.
    """

    def __init__(self, level: float, shape: tuple[int, int], seed: int, *, drift_frames: int = 30,
                 family: str = "tuning"):
        if level < 0:
            raise ValueError(f"noise level must be >= 0, got {level}")
        if family not in NOISE_FAMILIES:
            raise ValueError(f"unknown depth noise family {family!r}; known: {', '.join(NOISE_FAMILIES)}")
        self.level, self.shape, self.seed, self.drift = float(level), tuple(shape), int(seed), int(drift_frames)
        self.family = NOISE_FAMILIES[family]
        salt = [] if family == "tuning" else [0x4E1D]  # the held-out family draws from its own streams
        self._salt = salt
        rng = np.random.default_rng([self.seed, *salt, 0])
        f = self.family
        self._base = _smooth_field(rng, self.shape, f.base_cells) + f.global_scale * rng.normal()  # + a global offset
        self._keys: dict[int, np.ndarray] = {}

    def _key(self, k: int) -> np.ndarray:
        if k not in self._keys:
            rng = np.random.default_rng([self.seed, *self._salt, 1, k])
            self._keys[k] = _smooth_field(rng, self.shape, self.family.drift_cells)
        return self._keys[k]

    def scale_field(self, frame: int) -> np.ndarray:
        """The multiplicative depth-scale field (H, W) of video frame ``frame``."""
        k, r = divmod(frame, self.drift)
        a = r / self.drift
        drift = (1 - a) * self._key(k) + a * self._key(k + 1)
        f = self.family
        return 1.0 + self.level * (f.base_weight * self._base + f.drift_weight * drift)

    def tilt(self, frame: int, mask: np.ndarray, K: np.ndarray) -> np.ndarray:
        """(2,) the tilt ``(dz/dx, dz/dy)`` that frame ``frame``'s scale error gives a surface at ``mask``'s pixels.

        The scale field's least-squares gradient over the mask (per pixel) times the focal lengths ``K``: how
        much the error raises the depth per metre across a surface facing the camera (dimensionless; 0.1 is a
        tilt of 5.7°). The depth-dependent term and the per-pixel noise are left out. Neither the support plane
        nor the object's shape shows this tilt, and where it changes over a clip every rotation fitted to the
        object's depth follows it (``benchmarks/README.md``, stop 47). Zeros at level 0 or for fewer than 3 pixels.
        """
        v, u = np.nonzero(mask)
        if len(u) < 3 or self.level == 0:
            return np.zeros(2)
        A = np.stack([np.ones(len(u)), u - u.mean(), v - v.mean()], 1)
        coef = np.linalg.lstsq(A, self.scale_field(frame)[v, u].astype(np.float64), rcond=None)[0]
        return coef[1:] * np.array([K[0, 0], K[1, 1]])

    def apply(self, depth: np.ndarray, frame: int) -> np.ndarray:
        """Noisy copy of ``depth`` (metres, 0 = none) for video frame ``frame``; 0 marks holes."""
        import cv2

        d = np.asarray(depth, dtype=np.float32)
        if self.level == 0:
            return d.copy()
        f = self.family
        rng = np.random.default_rng([self.seed, *self._salt, 2, frame])
        valid = d > 0
        scale = self.scale_field(frame)
        if f.depth_slope:
            scale = scale + self.level * f.depth_slope * (np.maximum(d, 0.5) - 0.5)
        out = d * scale.astype(np.float32)
        out *= 1.0 + f.pixel * self.level * rng.normal(size=d.shape).astype(np.float32)
        # flying pixels: at depth discontinuities, values smeared between the two sides
        k = np.ones((3, 3), np.uint8)
        hi = cv2.dilate(np.where(valid, d, 0), k)
        lo = cv2.erode(np.where(valid, d, np.inf).astype(np.float32), k)
        edge = valid & (hi - lo > f.edge_jump) & (rng.random(d.shape) < f.edge_rate)
        mix = rng.random(d.shape).astype(np.float32)
        out[edge] = (lo + mix * (hi - lo))[edge] * scale[edge]
        # holes: blobs covering about `level` (times the family's rate) of the image
        blobs = _smooth_field(rng, d.shape, cells=f.hole_cells)
        holes = blobs > np.quantile(blobs, 1.0 - min(0.5, f.hole_rate * self.level))
        out[holes | ~valid] = 0.0
        return out
