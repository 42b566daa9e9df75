"""Aria camera models without projectaria-tools: FisheyeRadTanThinPrism (FISHEYE624) projection and
undistortion to a pinhole image.

Parameters (15, single focal): ``[f, cx, cy, k0..k5, p0, p1, s0..s3]``; with 16 (Quest 3 style),
``[fx, fy, cx, cy, ...]``. For a camera point (x, y, z), OpenCV axes: ``a, b = x/z, y/z``,
``r = |(a, b)|``, ``θ = atan(r)``, ``θd = θ (1 + k0 θ² + ... + k5 θ¹²)``, ``u_r = θd (a, b) / r``;
tangential ``u_t = 2 (u_r·p) u_r + |u_r|² p``; thin prism ``(s0 ρ + s1 ρ², s2 ρ + s3 ρ²)`` with
``ρ = |u_r|²``; pixel ``= f (u_r + u_t + prism) + c``.
"""

from __future__ import annotations

import numpy as np

#: the official release's undistorted pinhole for the 1408² Aria RGB image
RELEASE_PINHOLE = {"width": 1408, "height": 1408, "f": 605.343, "c": 703.5}


def split_params(params) -> tuple[float, float, float, float, np.ndarray, np.ndarray, np.ndarray]:
    p = np.asarray(params, dtype=np.float64)
    if len(p) == 15:
        fx = fy = p[0]
        cx, cy, rest = p[1], p[2], p[3:]
    elif len(p) == 16:
        fx, fy, cx, cy, rest = p[0], p[1], p[2], p[3], p[4:]
    else:
        raise ValueError(f"FISHEYE624 needs 15 or 16 parameters, got {len(p)}")
    return fx, fy, cx, cy, rest[:6], rest[6:8], rest[8:12]


def fisheye624_project(points: np.ndarray, params) -> np.ndarray:
    """(..., 3) camera points -> (..., 2) pixels with the FisheyeRadTanThinPrism model."""
    fx, fy, cx, cy, k, p, s = split_params(params)
    P = np.asarray(points, dtype=np.float64)
    a, b = P[..., 0] / P[..., 2], P[..., 1] / P[..., 2]
    r = np.sqrt(a * a + b * b)
    th = np.arctan(r)
    th2 = th * th
    poly = 1 + th2 * (k[0] + th2 * (k[1] + th2 * (k[2] + th2 * (k[3] + th2 * (k[4] + th2 * k[5])))))
    scale = np.where(r > 1e-12, th * poly / np.maximum(r, 1e-12), 1.0)
    u, v = a * scale, b * scale
    rho = u * u + v * v
    dot2 = 2 * (u * p[0] + v * p[1])
    ud = u + dot2 * u + rho * p[0] + s[0] * rho + s[1] * rho * rho
    vd = v + dot2 * v + rho * p[1] + s[2] * rho + s[3] * rho * rho
    return np.stack([fx * ud + cx, fy * vd + cy], axis=-1)


#: rotation of the upright camera frame from the sensor frame: the upright image is the sensor image turned 90°
#: clockwise (the Ego-Exo4D MP4s, the paper's ``np.rot90(k=3)``): x_up = -y_sensor, y_up = x_sensor
R_UPRIGHT_FROM_SENSOR = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class Rectifier:
    """Fisheye (sensor orientation) -> undistorted pinhole image, optionally upright; maps built once.

    The output is ``out_size`` (w, h) with focal ``f_out`` and principal point ``c_out`` (pixel centres at
    integers), defaulting to the official release's pinhole (1408², f = 605.343, c = 703.5) scaled to the
    image. With ``upright`` the output is turned 90° clockwise (as the person saw it) in the same remap, and
    :attr:`R_out_from_sensor` says how camera frames turn with it.

    Args:
        params: FISHEYE624 parameters for the *input* image's resolution.
        in_size: input (w, h). out_size, f_out, c_out: the pinhole output (defaults above).
        upright: turn the output upright.
    """

    def __init__(self, params, in_size: tuple[int, int], out_size: tuple[int, int] | None = None,
                 f_out: float | None = None, c_out: tuple[float, float] | None = None, *, upright: bool = False):
        """Build the remap tables."""
        w, h = out_size or in_size
        scale = w / RELEASE_PINHOLE["width"]
        f = f_out or RELEASE_PINHOLE["f"] * scale
        c = c_out or ((RELEASE_PINHOLE["c"] + 0.5) * scale - 0.5,) * 2
        self.params, self.in_size, self.out_size, self.upright = np.asarray(params, float), tuple(in_size), (w, h), upright
        self.K = np.array([[f, 0, c[0]], [0, f, c[1]], [0, 0, 1.0]])
        self.R_out_from_sensor = R_UPRIGHT_FROM_SENSOR if upright else np.eye(3)
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays = np.stack([(u - c[0]) / f, (v - c[1]) / f, np.ones_like(u)], -1)
        if upright:  # output rays to the sensor frame: r_sensor = Rᵀ r_out, i.e. rows times R
            rays = rays @ self.R_out_from_sensor
        uv = fisheye624_project(rays, self.params)
        self.map_x, self.map_y = uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32)

    def image(self, image: np.ndarray) -> np.ndarray:
        """The rectified image (bilinear; black outside the fisheye image)."""
        import cv2

        return cv2.remap(image, self.map_x, self.map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def mask(self, mask: np.ndarray) -> np.ndarray:
        """A rectified boolean (or label) mask (nearest neighbour, so labels stay labels)."""
        import cv2

        m = np.asarray(mask)
        out = cv2.remap(m.astype(np.uint8) if m.dtype == bool else m, self.map_x, self.map_y,
                        interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
        return out.astype(bool) if m.dtype == bool else out


def undistort_maps(params, out_size: tuple[int, int], f_out: float, c_out: tuple[float, float]):
    """cv2.remap maps taking a fisheye image to a pinhole image of ``out_size`` (w, h), focal ``f_out``."""
    r = Rectifier(params, out_size, out_size, f_out, c_out)
    return r.map_x, r.map_y


def undistort(image: np.ndarray, params, out_size: tuple[int, int] | None = None, f_out: float | None = None,
              c_out: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Undistort one sensor-orientation fisheye image to a pinhole image; returns ``(image, K)``.

    Defaults follow the release (1408², f = 605.343, c = 703.5), scaled to the image's size. For many frames
    of one camera, build a :class:`Rectifier` once instead.
    """
    h, w = image.shape[:2]
    r = Rectifier(params, (w, h), out_size, f_out, c_out)
    return r.image(image), r.K


def scale_params(params, factor: float):
    """FISHEYE624 parameters for an image resized by ``factor`` (focal lengths and centre scale)."""
    p = np.asarray(params, dtype=np.float64).copy()
    n = 1 if len(p) == 15 else 2
    p[: n + 2] *= factor
    p[n : n + 2] = (np.asarray(params, float)[n : n + 2] + 0.5) * factor - 0.5
    return p
