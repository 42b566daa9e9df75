"""Trajectory records straight from the synthetic world's motions.

Trajectory records straight from the synthetic world's motions (ground truth, first frame rendered small),
for model benchmarks and tests that need hundreds of samples without running extraction.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np


def synthetic_records(n: int, seed: int = 0, *, size: int = 64, split: str = "train", n_points: int = 512,
                      directed: bool = True, verbs: tuple[str, ...] | None = None) -> list[dict]:
    """Ground-truth trajectory records of synthetic takes.

    ``directed`` (default): descriptions that say where the object goes, tilts or turns decide it (see
    ``TakeConfig.directed``), so a text-conditioned model can be measured against text-blind ones. ``verbs``:
    only these motions (``TakeConfig.verbs`` draws them where the object allows; takes with others are
    skipped), and then exactly ``n`` records; without, ``n`` takes, those without a rigid motion skipped.

    ``n`` records with ``positions``, ``rotvecs`` (first-frame camera, relative to t=0), the first frame,
    the object's first-frame cloud ``points`` ((n_points, 6): xyz metres + rgb), its ``depth`` (uint16 mm),
    intrinsics and the description; 20 fps over each action's span.
    """
    from egotraj_builders.pipeline import sample_cloud
    from egotraj_builders.synthetic.truth import trajectory as trajectory_from_poses
    from egotraj_builders.synthetic.world import TakeConfig, sample_take

    from egotraj_data.geometry import backproject_depth, transform_points
    from egotraj_data.text import extract_verb, normalize_description

    cfg = TakeConfig(width=size, height=size, supersample=1, actions=1, fps=20.0, towel_prob=0.0,
                     directed=directed, verbs=verbs)
    out = []
    for i in range(n if verbs is None else 30 * n):
        if verbs is not None and len(out) == n:
            break
        take = sample_take(int(np.random.default_rng([seed, i]).integers(2**31)), replace(cfg))
        a = take.actions[0]
        t = np.arange(take.n_frames) / cfg.fps
        fr = np.flatnonzero((t >= a.start_s) & (t <= a.end_s))
        if len(fr) < 2 or not a.rigid or (verbs is not None and a.verb not in verbs):
            continue
        body = take.body(a.body)
        h = body.meta.get("dims", (0, 0, 0.05))[2]
        c_world = transform_points(take.poses[a.body][fr[0]], np.array([[0.0, 0.0, h / 2]]))[0]
        c0 = transform_points(np.linalg.inv(take.camera[fr[0]]), c_world[None])[0]
        gt = trajectory_from_poses(take.camera[fr], take.poses[a.body][fr], c0)
        K = take.K
        frame = take.render_frame(int(fr[0]))
        sel = (frame.instance == body.instance_id) & (frame.depth > 0)
        pts, _ = backproject_depth(np.where(sel, frame.depth, 0.0), K)
        if not sel.any():
            continue
        out.append({"key": f"synth_{seed}_{i:05d}", "split": split, "action_description": a.text,
                    "action_normalized": normalize_description(a.text), "verb": extract_verb(a.text),
                    "object_name": a.object_name, "positions": gt["positions"].astype(np.float32),
                    "rotvecs": gt["rotvecs"].astype(np.float32), "image": frame.rgb,
                    "points": sample_cloud(pts[sel], frame.rgb[sel] / 255.0, n_points),
                    "depth": np.round(frame.depth * 1000).astype(np.uint16),
                    "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": size, "height": size,
                    "motion": a.verb})
    return out
