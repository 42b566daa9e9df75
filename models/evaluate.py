"""Evaluation in the paper's layout: Tab. 3 (3D ADE/FDE, 2D ADE/FDE, GD) and Tab. 5 (best-of-1/3/10).

Predictions are (T, 6) trajectories or ``None`` when a generation could not be parsed (counted in
``n_malformed``, never dropped silently); they are padded with their last pose or cut to the ground
truth's length. 2D errors are image-size-normalised; GD in radians as the paper (degrees beside).
"""

from __future__ import annotations

import json

import numpy as np

from egotraj_data import metrics
from egotraj_data.geometry import intrinsics_matrix

COLUMNS = ("ade", "fde", "ade_2d", "fde_2d", "gd")


def table3_row(preds: list[np.ndarray | None], gts: list[np.ndarray], records: list[dict], *,
               rotation: str = "rpy") -> dict:
    """Tab. 3 metrics of one model over ``records`` (for intrinsics and image sizes)."""
    K = np.stack([intrinsics_matrix(r["fx"], r["fy"], r["cx"], r["cy"]) for r in records])
    size = np.array([[r["width"], r["height"]] for r in records], float)
    rep = metrics.evaluate(preds, gts, K=K, image_size=size, rotation=rotation)
    return {"ade": rep["ade"], "fde": rep["fde"], "ade_2d": rep["ade_2d"], "fde_2d": rep["fde_2d"],
            "gd": rep.get("gd_rad", float("nan")), "gd_deg": rep.get("gd_deg", float("nan")),
            "n": rep["n"], "n_malformed": rep["n_invalid"]}


def relative_to_still(preds: list[np.ndarray | None], gts: list[np.ndarray]) -> float:
    """ADE / "still"'s ADE + GD / "still"'s GD: position and rotation weighed alike, as a validation score.

    "Still" predicts the first pose for every step (:class:`~egotraj_models.baselines.StillBaseline`); a term
    whose "still" figure is 0 (no motion of that kind in ``gts``) is left out. 0 is a perfect model, 2 (or 1)
    one no better than "still". ``preds``, ``gts``: (T, 6) ``[x, y, z, roll, pitch, yaw]``.
    """
    from egotraj_models.baselines import StillBaseline

    still = [StillBaseline().predict(g[0, :3], len(g)) for g in gts]
    score = 0.0
    for fn in (metrics.ade, lambda p, g: metrics.geodesic_distance(p, g, rotation="rpy")):
        ref = fn(still, gts)
        if ref > 1e-9:
            score += fn(preds, gts) / ref
    return float(score)


def table5_row(samples: list[list[np.ndarray | None]], gts: list[np.ndarray], ns=(1, 3, 10)) -> dict:
    """Best-of-N ADE / FDE (min over the first N samples of each instance)."""
    out = {}
    for n in ns:
        if all(len(s) >= n for s in samples):
            sub = [s[:n] for s in samples]
            out[f"best_of_{n}_ade"] = metrics.best_of_n(sub, gts, metric="ade")
            out[f"best_of_{n}_fde"] = metrics.best_of_n(sub, gts, metric="fde")
    return out


def format_table3(rows: dict[str, dict]) -> str:
    """Tab. 3 as aligned text."""
    lines = [f"{'model':<28}{'3D ADE':>8}{'3D FDE':>8}{'2D ADE':>8}{'2D FDE':>8}{'GD':>8}{'malformed':>11}"]
    for name, r in rows.items():
        lines.append(f"{name:<28}{r['ade']:8.3f}{r['fde']:8.3f}{r['ade_2d']:8.3f}{r['fde_2d']:8.3f}{r['gd']:8.3f}"
                     f"{r.get('n_malformed', 0):>6}/{r.get('n', 0)}")
    return "\n".join(lines)


def format_table5(rows: dict[str, dict]) -> str:
    """Tab. 5 (best-of-N ADE) as aligned text."""
    lines = [f"{'model':<28}" + "".join(f"{f'best-of-{n} ADE':>16}" for n in (1, 3, 10))]
    for name, r in rows.items():
        lines.append(f"{name:<28}" + "".join(f"{r.get(f'best_of_{n}_ade', float('nan')):16.3f}" for n in (1, 3, 10)))
    return "\n".join(lines)


def to_json(table3: dict, table5: dict) -> str:
    """Both tables as JSON."""
    return json.dumps({"table3": table3, "table5": table5}, indent=1, default=float)


#: verb families of the synthetic world's motions, for per-family breakdowns
VERB_FAMILIES = {"translate": ("pick up", "lift", "put down", "move", "push", "pull", "hand over"),
                 "rotate": ("rotate", "flip", "pour"), "oscillate": ("shake", "stir"), "open": ("open",)}


def by_family(preds: list, gts: list[np.ndarray], records: list[dict], key: str = "motion") -> dict:
    """Tab. 3 metrics per verb family (:data:`VERB_FAMILIES`, by each record's ``key``), families present only."""
    out = {}
    for fam, verbs in VERB_FAMILIES.items():
        idx = [i for i, r in enumerate(records) if r.get(key) in verbs]
        if idx:
            out[fam] = table3_row([preds[i] for i in idx], [gts[i] for i in idx], [records[i] for i in idx])
    return out


#: paired descriptions: the phrase, and the sign of the first-frame camera axis it moves the object along
#: (x right; z away from the wearer: a camera looking ahead and down at the table)
DIRECTION_PAIRS = {"to the left of the table": (0, -1), "to the right of the table": (0, 1),
                   "forward on the table": (2, 1), "closer to himself": (2, -1)}


def direction_agreement(predict, records: list[dict]) -> dict:
    """How often a model moves the object the way the description says, over paired descriptions.

    Every record becomes four, ``"C moves the <object> <phrase>."`` for each :data:`DIRECTION_PAIRS`
    phrase, first frame and initial pose unchanged; ``predict(records) -> [(T, 6) or None]``. Returns the
    share of predictions whose final displacement has the phrase's sign on its axis, per phrase and overall.
    """
    from egotraj_data.text import normalize_description

    if not records:
        return {}
    variants, wants = [], []
    for r in records:
        for phrase, want in DIRECTION_PAIRS.items():
            text = f"C moves the {r.get('object_name', 'object')} {phrase}."
            variants.append({**r, "action_description": text, "action_normalized": normalize_description(text)})
            wants.append((phrase, *want))
    preds = predict(variants)
    hits: dict[str, list[bool]] = {p: [] for p in DIRECTION_PAIRS}
    for p, (phrase, axis, sign) in zip(preds, wants):
        hits[phrase].append(p is not None and sign * (p[-1, axis] - p[0, axis]) > 0)
    out = {p: float(np.mean(h)) for p, h in hits.items()}
    out["all"] = float(np.mean([x for h in hits.values() for x in h]))
    return out
