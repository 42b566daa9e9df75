"""Trajectory metrics of the paper (Tab. 3 and Tab. 5): ADE/FDE in 3D and 2D, geodesic distance, best-of-N.

Every metric takes ``(pred, gt, ...)`` and returns the batch mean, or the per-sample values with
``reduce=False``. ``pred`` and ``gt`` are (B, T, D) arrays, or sequences of (T_i, D) arrays whose
lengths may differ: a prediction is padded with its last pose or cut to its ground truth's length (the
paper's rule). A prediction that could not be parsed is ``None``; it is never skipped silently: the
default ``on_invalid="raise"`` raises, ``"ignore"`` leaves it out of the mean with a warning that
counts it, and :func:`evaluate` reports the count beside the metrics.

Convention: positions are the first 3 columns, metres, camera coordinates (OpenCV axes).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Literal

import numpy as np

from egotraj_data.geometry import convert_rotation, geodesic_angle, project

OnInvalid = Literal["raise", "ignore"]


def pad_or_cut(pred: np.ndarray, length: int) -> np.ndarray:
    """Pad (T, D) ``pred`` with its last row, or cut it, to ``length`` rows (the paper's rule)."""
    pred = np.asarray(pred, dtype=np.float64)
    if pred.ndim != 2 or len(pred) == 0:
        raise ValueError(f"prediction must be a non-empty (T, D) array, got shape {pred.shape}")
    if len(pred) >= length:
        return pred[:length]
    return np.concatenate([pred, np.repeat(pred[-1:], length - len(pred), axis=0)])


def _align(pred, gt, on_invalid: OnInvalid) -> tuple[list[np.ndarray | None], list[np.ndarray]]:
    gts = [np.asarray(g, dtype=np.float64) for g in gt]
    preds = list(pred)
    if len(preds) != len(gts):
        raise ValueError(f"got {len(preds)} predictions for {len(gts)} ground truths")
    out: list[np.ndarray | None] = []
    for i, (p, g) in enumerate(zip(preds, gts)):
        if g.ndim != 2:
            raise ValueError(f"ground truth {i} must be (T, D), got shape {g.shape}")
        if p is None:
            out.append(None)
            continue
        p = pad_or_cut(p, len(g))
        if p.shape[1] < g.shape[1] and p.shape[1] < 3:
            raise ValueError(f"prediction {i} has {p.shape[1]} columns, ground truth {g.shape[1]}")
        out.append(p)
    n_bad = sum(p is None for p in out)
    if n_bad and on_invalid == "raise":
        raise ValueError(f"{n_bad} of {len(out)} predictions are invalid (None); pass on_invalid='ignore' "
                         "to leave them out of the mean, or use evaluate() to report them")
    if n_bad:
        warnings.warn(f"{n_bad} of {len(out)} predictions are invalid and left out of the mean", stacklevel=3)
    return out, gts


def _reduce(values: np.ndarray, reduce: bool):
    if not reduce:
        return values
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if len(finite) else float("nan")


def _per_sample(pred, gt, fn, on_invalid: OnInvalid) -> np.ndarray:
    preds, gts = _align(pred, gt, on_invalid)
    return np.array([np.nan if p is None else fn(p, g) for p, g in zip(preds, gts)], dtype=np.float64)


def ade(pred, gt, *, reduce: bool = True, on_invalid: OnInvalid = "raise"):
    """Average displacement error: mean over steps of the L2 distance of xyz (metres)."""
    f = lambda p, g: np.linalg.norm(p[:, :3] - g[:, :3], axis=-1).mean()  # noqa: E731
    return _reduce(_per_sample(pred, gt, f, on_invalid), reduce)


def fde(pred, gt, *, reduce: bool = True, on_invalid: OnInvalid = "raise"):
    """Final displacement error: L2 distance of xyz at the last ground-truth step (metres)."""
    f = lambda p, g: np.linalg.norm(p[-1, :3] - g[-1, :3])  # noqa: E731
    return _reduce(_per_sample(pred, gt, f, on_invalid), reduce)


def _pixels(p: np.ndarray, K: np.ndarray, size: tuple[float, float] | None) -> np.ndarray:
    uv = project(p[:, :3], K, min_depth=1e-3)
    return uv / np.asarray(size, dtype=np.float64) if size is not None else uv


def _k_list(K, n: int) -> list[np.ndarray]:
    K = np.asarray(K, dtype=np.float64)
    return [K] * n if K.ndim == 2 else list(K)


def _size_list(image_size, n: int):
    if image_size is None:
        return [None] * n
    s = np.asarray(image_size, dtype=np.float64)
    return [tuple(s)] * n if s.ndim == 1 else [tuple(r) for r in s]


def _metric_2d(pred, gt, K, image_size, last: bool, reduce: bool, on_invalid: OnInvalid):
    preds, gts = _align(pred, gt, on_invalid)
    Ks, sizes = _k_list(K, len(gts)), _size_list(image_size, len(gts))
    vals = []
    for p, g, k, s in zip(preds, gts, Ks, sizes):
        if p is None:
            vals.append(np.nan)
            continue
        d = np.linalg.norm(_pixels(p, k, s) - _pixels(g, k, s), axis=-1)
        vals.append(d[-1] if last else np.nanmean(d) if np.isfinite(d).any() else np.nan)
    return _reduce(np.array(vals, dtype=np.float64), reduce)


def ade_2d(pred, gt, K, *, image_size=None, reduce: bool = True, on_invalid: OnInvalid = "raise"):
    """ADE after projecting xyz with the pinhole ``K`` ((3,3) or (B,3,3)).

    In pixels, or in image-size-normalised units when ``image_size=(width, height)`` (per sample
    allowed as (B, 2)): u / width, v / height. Points closer than 1 mm to the camera plane are
    undefined in 2D and excluded from that step's mean.
    """
    return _metric_2d(pred, gt, K, image_size, False, reduce, on_invalid)


def fde_2d(pred, gt, K, *, image_size=None, reduce: bool = True, on_invalid: OnInvalid = "raise"):
    """FDE after projection; units as :func:`ade_2d`."""
    return _metric_2d(pred, gt, K, image_size, True, reduce, on_invalid)


def geodesic_distance(
    pred, gt, *, rotation: str = "rotvec", degrees: bool = False, reduce: bool = True,
    on_invalid: OnInvalid = "raise",
):
    """Geodesic rotation distance ``arccos((tr(R*ᵀR) - 1) / 2)`` averaged over steps.

    Args:
        pred: (B, T, D) where the rotation is columns ``3:6`` (``rotation="rotvec"`` or ``"rpy"``),
            ``3:7`` (``"quat"``, scalar-last); or (B, T, 3) / (B, T, 4) arrays holding only rotations
            (detected by the width); or a length-B sequence of (T_i, D) arrays.
        gt: the ground truth, shaped as ``pred``.
        rotation: the rotation parameterisation, ``"rotvec"``, ``"rpy"`` or ``"quat"``.
        degrees: report degrees instead of radians.
        reduce: the mean over instances (else the (B,) per-instance values).
        on_invalid: ``"raise"`` on an invalid (None) prediction, or ``"ignore"`` it (left out of the mean).
    """
    width = {"rotvec": 3, "rpy": 3, "quat": 4}[rotation]

    def f(p: np.ndarray, g: np.ndarray) -> float:
        rp = p[:, -width:] if p.shape[1] == width else p[:, 3 : 3 + width]
        rg = g[:, -width:] if g.shape[1] == width else g[:, 3 : 3 + width]
        src = "quat" if rotation == "quat" else rotation
        ang = geodesic_angle(convert_rotation(rg, src, "matrix"), convert_rotation(rp, src, "matrix"))
        return float(np.degrees(ang.mean()) if degrees else ang.mean())

    return _reduce(_per_sample(pred, gt, f, on_invalid), reduce)


def best_of_n(samples, gt, *, metric: str = "ade", reduce: bool = True, **kw):
    """Best-of-N (the paper's Tab. 5): per instance, the minimum of ``metric`` over its N samples.

    Args:
        samples: (B, N, T, D) array, or a length-B sequence of length-N sequences of (T_i, D) arrays
            (``None`` for an invalid sample: it never wins).
        gt: length-B ground truths, (T_i, D) each.
        metric: ``"ade"``, ``"fde"`` or ``"gd"``.
        reduce: the mean over instances (else the (B,) per-instance values).
        **kw: passed to the metric (e.g. ``rotation`` for ``"gd"``).
    """
    fn = {"ade": ade, "fde": fde, "gd": geodesic_distance}[metric]
    gts = [np.asarray(g) for g in gt]
    if len(samples) != len(gts):
        raise ValueError(f"got samples for {len(samples)} instances and {len(gts)} ground truths")
    best = []
    for cand, g in zip(samples, gts):
        with warnings.catch_warnings():  # invalid samples simply never win
            warnings.simplefilter("ignore")
            vals = fn(list(cand), [g] * len(cand), reduce=False, on_invalid="ignore", **kw)
        best.append(np.nanmin(vals) if np.isfinite(vals).any() else np.nan)
    return _reduce(np.array(best), reduce)


def evaluate(
    pred: Sequence[np.ndarray | None], gt: Sequence[np.ndarray], *, K=None, image_size=None,
    rotation: str = "rotvec",
) -> dict[str, float | int]:
    """All Tab. 3 columns at once, with the count of invalid predictions reported, not hidden.

    Invalid predictions (``None``) are excluded from the means and counted in ``n_invalid``.
    Returns keys ``ade, fde, ade_2d, fde_2d`` (normalised if ``image_size`` is given), ``gd_rad``,
    ``gd_deg``, ``n``, ``n_valid``, ``n_invalid``.
    """
    kw = {"on_invalid": "ignore"}
    n_invalid = sum(p is None for p in pred)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out: dict[str, float | int] = {"ade": ade(pred, gt, **kw), "fde": fde(pred, gt, **kw)}
        if K is not None:
            out["ade_2d"] = ade_2d(pred, gt, K, image_size=image_size, **kw)
            out["fde_2d"] = fde_2d(pred, gt, K, image_size=image_size, **kw)
        if all(np.asarray(g).shape[1] >= 6 for g in gt):
            gd = geodesic_distance(pred, gt, rotation=rotation, **kw)
            out["gd_rad"], out["gd_deg"] = gd, float(np.degrees(gd))
    out.update(n=len(gt), n_valid=len(gt) - n_invalid, n_invalid=n_invalid)
    return out
