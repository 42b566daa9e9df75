"""Aria camera models without projectaria-tools.

Aria camera models without projectaria-tools: FisheyeRadTanThinPrism (FISHEYE624) projection and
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
    """``(fx, fy, cx, cy, radial k0..k5, tangential p0 p1, thin-prism s0..s3)`` of 15 (one focal) or 16 parameters."""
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


def fisheye624_unproject(uv: np.ndarray, params, *, iters: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """(..., 2) pixels -> (..., 3) camera rays with z = 1, and (...) whether the inversion converged.

    Inverts :func:`fisheye624_project`: Newton on the tangential and thin-prism terms (2-D), then on the
    radial polynomial ``θd(θ)`` (1-D). Rays beyond 89° off-axis (no z = 1 ray) or where Newton did not
    converge to 1e-9 are flagged False (their values are then not to be used).
    """
    fx, fy, cx, cy, k, p, s = split_params(params)
    q = np.asarray(uv, dtype=np.float64)
    d = np.stack([(q[..., 0] - cx) / fx, (q[..., 1] - cy) / fy], -1)
    w = d.copy()
    for _ in range(iters):
        rho = (w**2).sum(-1, keepdims=True)
        dot = (w * p).sum(-1, keepdims=True)
        f = w + 2 * dot * w + rho * p + np.concatenate(
            [s[0] * rho + s[1] * rho**2, s[2] * rho + s[3] * rho**2], -1) - d
        J = np.eye(2) * (1 + 2 * dot)[..., None] + 2 * w[..., :, None] * p + 2 * p[:, None] * w[..., None, :]
        J[..., 0, :] += 2 * (s[0] + 2 * s[1] * rho) * w
        J[..., 1, :] += 2 * (s[2] + 2 * s[3] * rho) * w
        w = w - np.linalg.solve(J, f[..., None])[..., 0]
    ok = np.abs(f).max(-1) < 1e-9
    th_d = np.linalg.norm(w, axis=-1)
    th = th_d.copy()
    for _ in range(iters):
        t2 = th * th
        poly = 1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * (k[3] + t2 * (k[4] + t2 * k[5])))))
        dpoly = t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * (9 * k[3] + t2 * (11 * k[4] + 13 * t2 * k[5])))))
        g = th * poly - th_d
        th = th - g / (poly + dpoly)
    ok &= (np.abs(g) < 1e-9) & (th < np.radians(89.0)) & (th >= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(th_d > 1e-12, np.tan(np.minimum(th, np.radians(89.0))) / np.maximum(th_d, 1e-12), 1.0)
    return np.concatenate([w * scale[..., None], np.ones(w.shape[:-1] + (1,))], -1), ok


def rescale_rgb_params(params, native_width: int) -> np.ndarray:
    """FISHEYE624 parameters of Aria's RGB camera for its 1408-pixel image.

    Factory calibrations describe the 2880² sensor readout, which the recorded 1408² image is a 0.5 x
    downscale of after a 32-pixel crop on each side (projectaria-tools' ``rescale``: principal point minus
    the offset, then every focal and centre times the scale); 1408-wide parameters are returned as they are.
    """
    p = np.asarray(params, dtype=np.float64).copy()
    if native_width == 1408:
        return p
    if native_width != 2880:
        raise ValueError(f"Aria RGB calibrations are for 1408 or 2880 pixels, got {native_width}")
    n = 1 if len(p) == 15 else 2
    p[n : n + 2] -= 32.0
    p[: n + 2] *= 0.5
    return p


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
        """Rectify a mask or label image (a depth map: :meth:`depth`, which calls this at edges).

        A rectified mask: boolean masks are interpolated and thresholded at 0.5 (the edge keeps its sub-pixel
        place), labels and other values are taken from the nearest pixel (values stay values).
        """
        import cv2

        m = np.asarray(mask)
        if m.dtype == bool:
            soft = cv2.remap(m.astype(np.float32), self.map_x, self.map_y, interpolation=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT)
            return soft >= 0.5
        return cv2.remap(m, self.map_x, self.map_y, interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)

    def depth(self, depth: np.ndarray, edge_rel: float = 0.02) -> np.ndarray:
        """Rectify a depth map (metres along the optical axis, NaN where nothing was hit).

        An output pixel whose four input neighbours all have depth, within ``edge_rel`` of the nearest of them,
        takes their bilinear interpolation: on a surface, the depth of the pixel's own ray. Elsewhere (an
        object's outline, beside a hole) it takes the nearest input pixel's depth, as :meth:`mask` does, so that
        no depth is made up between two surfaces. The nearest pixel alone gives the depth of a ray up to half an
        input pixel away: on a synthetic take's 448² fisheye, against the same scene rendered through the
        pinhole, the objects' pixels are 1.1 mm off in the median (3.4 mm at the 90th percentile) that way and
        0.004 mm (0.17 mm) this way (``tests/builders/readers/test_aria.py``).
        """
        src = np.asarray(depth)
        d = src.astype(np.float64)
        h, w = d.shape
        x, y = self.map_x.astype(np.float64), self.map_y.astype(np.float64)
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = x - x0, y - y0
        inside = (x0 >= 0) & (y0 >= 0) & (x0 + 1 < w) & (y0 + 1 < h)
        x0, y0 = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
        c = np.stack([d[y0, x0], d[y0, x0 + 1], d[y0 + 1, x0], d[y0 + 1, x0 + 1]])
        wt = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
        with np.errstate(invalid="ignore"):
            smooth = inside & np.all(np.isfinite(c), axis=0) & (np.ptp(c, axis=0) <= edge_rel * c.min(axis=0))
            out = np.where(smooth, np.sum(wt * c, axis=0), self.mask(src))
        return out.astype(src.dtype)

    def box(self, box) -> tuple[float, float, float, float] | None:
        """Rectify a bounding box.

        A fisheye-pixel box ``[x1, y1, x2, y2]`` -> the box of its outline in the output image, clipped to
        it; None when the outline leaves the fisheye model's domain or misses the output entirely.
        """
        x1, y1, x2, y2 = (float(v) for v in box)
        s = np.linspace(0.0, 1.0, 33)
        edge = np.concatenate([np.c_[x1 + s * (x2 - x1), np.full_like(s, y1)], np.c_[x1 + s * (x2 - x1), np.full_like(s, y2)],
                               np.c_[np.full_like(s, x1), y1 + s * (y2 - y1)], np.c_[np.full_like(s, x2), y1 + s * (y2 - y1)]])
        rays, ok = fisheye624_unproject(edge, self.params)
        if not ok.all():
            return None
        cam = rays @ self.R_out_from_sensor.T
        uv = cam[:, :2] / cam[:, 2:] * self.K[0, 0] + self.K[:2, 2]
        w, h = self.out_size
        lo, hi = np.clip(uv.min(0), 0, [w - 1, h - 1]), np.clip(uv.max(0), 0, [w - 1, h - 1])
        if np.any(hi <= lo):
            return None
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def camera_from_sensor(self) -> np.ndarray:
        """(4, 4) ``T_sensor_from_out``: right-multiply a sensor camera pose to get the output camera's."""
        T = np.eye(4)
        T[:3, :3] = self.R_out_from_sensor.T
        return T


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
