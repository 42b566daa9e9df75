"""Synthetic world plausibility: how deep moved objects go into other bodies and the table, and what overlaps at rest.

Run: ``python benchmarks/synth_contact.py [--seeds 0-99] [--scene tuning|heldout] [--actions 1|2]``. Samples the
takes (no rendering) and prints, over their rigid actions, how many take the object more than 3 mm deeper into
another rigid body (convex hulls, :mod:`egotraj_builders.synthetic.contact`) or into the table than it was at the
action's start, the deepest, and the pairs of bodies with an object that overlap at rest in the first frame. Also
the seconds a take's sampling costs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from egotraj_builders.synthetic import contact
from egotraj_builders.synthetic.world import TakeConfig, sample_take


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def action_depths(take) -> list[tuple[str, float, float]]:
    """Per rigid action: (verb, metres deeper into another body, metres deeper into the table) than at its start."""
    out = []
    fps = take.config.fps
    for act in take.actions:
        body = take.body(act.body)
        if not body.rigid:
            continue
        frames = np.arange(int(np.ceil(act.start_s * fps)), min(take.n_frames, int(act.end_s * fps) + 2))
        moving, at = contact.Solid.of(body), take.poses[body.name][frames]
        others = contact.obstacles(take.bodies, body.name, frames, take.poses)
        table = [(contact.Solid.of(b), take.poses[b.name][frames]) for b in take.bodies if b.name == "table"]
        out.append((act.verb, contact.penetration(moving, at, others), contact.penetration(moving, at, table)))
    return out


def rest_overlaps(take) -> list[tuple[str, str, float]]:
    """Pairs of rigid bodies, at least one of them not static, that overlap by more than 3 mm in the first frame."""
    bodies = [b for b in take.bodies if b.rigid and b.name not in ("room", "table", "hand")]
    solids = {b.name: contact.Solid.of(b) for b in bodies}
    out = []
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            if a.meta.get("static") and b.meta.get("static"):
                continue
            depth = contact.overlap(solids[a.name], take.poses[a.name][0], solids[b.name], take.poses[b.name][0])
            if depth > contact.TOLERANCE_M:
                out.append((a.name, b.name, float(depth)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-99", help="a range, e.g. 0-99")
    ap.add_argument("--scene", choices=("tuning", "heldout"), default="tuning")
    ap.add_argument("--actions", type=int, default=1, help="actions per take (1: the clip layout's takes)")
    args = ap.parse_args()
    depths, overlaps, seconds = [], [], []
    for seed in _seeds(args.seeds):
        t0 = time.perf_counter()
        take = sample_take(seed, TakeConfig(scene=args.scene, actions=args.actions))
        seconds.append(time.perf_counter() - t0)
        depths += [(seed, *d) for d in action_depths(take)]
        overlaps += [(seed, *o) for o in rest_overlaps(take)]
    tol = contact.TOLERANCE_M
    into = [d for d in depths if d[2] > tol]
    sunk = [d for d in depths if d[3] > tol]
    print(f"{args.scene} takes {args.seeds} ({args.actions} action(s) each): {len(depths)} rigid actions; "
          f"sampling {np.median(seconds):.3f} s per take (median)")
    print(f"  deeper into another body by > {1000 * tol:.0f} mm: {len(into)}"
          + "".join(f"\n    seed {s} {v}: {100 * d:.2f} cm" for s, v, d, _ in into))
    print(f"  deeper into the table by > {1000 * tol:.0f} mm: {len(sunk)}"
          + "".join(f"\n    seed {s} {v}: {100 * d:.2f} cm" for s, v, _, d in sunk))
    print(f"  bodies overlapping at rest (an object among them): {len(overlaps)}"
          + "".join(f"\n    seed {s} {a} / {b}: {100 * d:.2f} cm" for s, a, b, d in overlaps))


if __name__ == "__main__":
    main()
