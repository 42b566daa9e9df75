"""Write one synthetic clip in the plain clip-directory contract that ``egotraj extract`` reads.

``rgb/%06d.jpg``, ``depth/%06d.png`` (uint16 mm; exact, or monocular-like noise with ``noise_level``;
omitted with ``depth=False``), ``intrinsics.json``, ``frames.json`` (the take's frame indices and times, with
``source_frames``), ``mask.png`` (first-frame object mask), ``meta.json``
(``fps``, ``action``, ``object``), ``ground_truth.json`` (the trajectory by the definitions in
``docs/ground_truth.md``, plus per-frame world poses) and ``ground_truth/instances/%06d.png``.
Frames are the action's span sampled at ``fps`` (20 by default), after ``lead_in_s`` seconds of lead-in (the
object at rest, ``meta.json`` ``lead_in_frames``) when asked for; the ground truth covers the action's frames.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from egotraj_builders.images import depth_png_bytes, jpeg_bytes, png_bytes
from egotraj_builders.synthetic import truth
from egotraj_builders.synthetic.io import JPEG_QUALITY, write_bytes, write_json
from egotraj_builders.synthetic.noise import MonocularDepthNoise
from egotraj_builders.synthetic.world import TakeConfig, sample_take
from tqdm import tqdm


def write_clip(out: Path, seed: int, config: TakeConfig | None = None, *, fps: float = 20.0, depth: bool = True,
               noise_level: float = 0.0, noise_family: str = "tuning", margin_s: float = 0.1,
               lead_in_s: float = 0.0, source_frames: bool = False, rigid_only: bool = True,
               progress: bool = True) -> dict:
    """Render one clip (one action) into ``out``; returns the ground truth dict written.

    ``symmetry_axis`` in the ground truth: the object's local z (the axis of a symmetric shape) in
    first-frame camera coordinates; ``symmetric`` whether its shape is a surface of revolution about it.
    ``lead_in_s``: seconds of frames before the action's (``margin_s`` early) start, written first; their
    camera poses relative to the first action frame are the ground truth's ``lead_in_camera_poses``.
    ``source_frames``: write ``frames.json`` with the take's frame indices, so that a depth-error model keyed
    by frame index gives an action frame the same error whatever lead-in comes before it.
    """
    cfg = replace(config or TakeConfig(), fps=fps, actions=1)
    if rigid_only:
        cfg = replace(cfg, towel_prob=0.0)
    take = sample_take(seed, cfg)
    act = take.actions[0]
    times = np.arange(take.n_frames) / fps
    frames = np.flatnonzero((times >= act.start_s - margin_s) & (times <= act.end_s + margin_s))
    lead = np.flatnonzero((times >= act.start_s - margin_s - lead_in_s) & (times < times[frames[0]] - 1e-9))
    lead = lead if lead_in_s > 0 else lead[:0]
    out = Path(out)
    body = take.body(act.body)
    K = take.K
    noise = MonocularDepthNoise(noise_level, (cfg.height, cfg.width), seed, family=noise_family) if noise_level > 0 else None
    first = None
    for j, i in enumerate(tqdm(np.r_[lead, frames], desc="render clip", disable=not progress)):
        fr = take.render_frame(int(i))
        first = fr if j == len(lead) else first
        write_bytes(out / "rgb" / f"{j:06d}.jpg", jpeg_bytes(fr.rgb, JPEG_QUALITY))
        if depth:
            d = noise.apply(fr.depth, int(i)) if noise else fr.depth
            write_bytes(out / "depth" / f"{j:06d}.png", depth_png_bytes(d))
        write_bytes(out / "ground_truth" / "instances" / f"{j:06d}.png", png_bytes(fr.instance))
    mask = first.instance == body.instance_id
    write_bytes(out / "mask.png", png_bytes(mask.astype(np.uint8) * 255))
    write_json(out / "intrinsics.json", {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
                                         "width": cfg.width, "height": cfg.height})
    if source_frames:
        shown = np.r_[lead, frames]
        write_json(out / "frames.json", {"frames": shown.tolist(), "times": times[shown].tolist()})
    write_json(out / "meta.json", {"fps": fps, "action": act.text, "object": act.object_name,
                                   **({"lead_in_frames": len(lead)} if len(lead) else {})})
    gt = truth.clip_truth(take.camera[frames], take.poses[act.body][frames], first.depth, first.instance,
                          body.instance_id, K, body.meta.get("category"))
    hand = next((b for b in take.bodies if b.name == "hand"), None)
    record = {k: gt[k] for k in ("positions", "rotvecs", "quaternions", "camera_poses")}  # the file's key order
    record.update(frames=frames.tolist(), fps=fps, verb=act.verb, verb_lemma=act.verb_lemma, text=act.text,
                  object_name=act.object_name, is_rigid=act.rigid, object_instance_id=body.instance_id,
                  hand_instance_id=hand.instance_id if hand else None, n_visible_points=gt["n_visible_points"],
                  noise_level=noise_level, seed=seed, scene=cfg.scene, category=body.meta.get("category"),
                  symmetric=gt["symmetric"],
                  table_tilt_deg=float(np.degrees(np.arccos(np.clip(take.poses["table"][frames[0], 2, 2], -1, 1)))),
                  base_above_table_m=float((np.linalg.inv(take.poses["table"][frames[0]])
                                            @ take.poses[act.body][frames[0]])[2, 3]),
                  symmetry_axis=gt["symmetry_axis"],
                  T_world_camera=take.camera[frames].tolist(), T_world_object=take.poses[act.body][frames].tolist(),
                  lead_in_frames=lead.tolist(),
                  lead_in_camera_poses=(np.linalg.inv(take.camera[frames[0]]) @ take.camera[lead]).tolist())
    write_json(out / "ground_truth.json", record)
    return record
