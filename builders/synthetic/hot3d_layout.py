"""Write synthetic clips in the HOT3D-Clips layout (``egotraj synth hot3d``).

``clip-%06d.tar`` with per-frame members ``%06d.image_214-1.jpg`` (the FISHEYE624 sensor image, sensor
orientation, as HOT3D stores images), ``%06d.cameras.json`` (the sensor camera's ``T_world_from_camera`` as
``quaternion_wxyz`` + ``translation_xyz``; calibration ``CameraModelType.FISHEYE624`` with 15
``projection_params`` for the stored image size, ``T_device_from_camera``), ``%06d.objects.json`` (keyed by BOP
id: ``T_world_from_object``, ``boxes_amodal`` and ``masks_modal`` (HOT3D RLE) in fisheye pixels,
``visibilities_modeled``) and ``%06d.info.json``; plus ``object_models/obj_%06d.glb`` (metres),
``models_info.json``, ``clip_definitions.json``, ``clip_splits.json`` (a Quest 3 clip id listed too, without
a tar: readers skip Quest 3) and the ``ground_truth/`` sidecar. Amodal masks are not written (they need a render
per object); ``boxes_amodal`` are the fisheye projections of the mesh vertices.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from egotraj_builders.images import jpeg_bytes
from egotraj_builders.synthetic import aria_device as aria
from egotraj_builders.synthetic.io import JPEG_QUALITY, TarWriter, rle_encode, write_json
from egotraj_builders.synthetic.render import Renderer
from egotraj_builders.synthetic.sidecar import write_frame_truth, write_take_truth
from egotraj_builders.synthetic.world import TakeConfig, sample_take
from tqdm import tqdm

from egotraj_data.geometry import matrix_to_quat, xyzw_to_wxyz

STREAM = "214-1"
#: synthetic category -> HOT3D object names with their real BOP ids
HOT3D_OBJECTS = {
    "mug": ((9, "mug_white"), (8, "mug_patterned")), "bowl": ((2, "bowl"),),
    "spoon": ((4, "spoon_wooden"),), "bottle": ((13, "bottle_mustard"), (14, "bottle_bbq"), (15, "bottle_ranch")),
    "cylinder": ((10, "can_soup"), (11, "can_parmesan"), (12, "can_tomato_sauce")),
    "box": ((17, "carton_milk"), (18, "carton_oj"), (20, "food_waffles")), "knife": ((6, "spatula_red"),),
    "sphere": ((27, "dino_toy"), (26, "birdhouse_toy")),
}
EPOCH_NS = 56_752_108_188_860  # HOT3D-like TIME_CODE origin


def _pose_dict(T: np.ndarray) -> dict:
    return {"quaternion_wxyz": xyzw_to_wxyz(matrix_to_quat(T[:3, :3])).tolist(), "translation_xyz": T[:3, 3].tolist()}


def _assign_bop_ids(take) -> dict[str, tuple[int, str]]:
    """Give every object instance its own BOP id and HOT3D name (fresh ids >= 100 once the real ones run out)."""
    used: dict[str, int] = {}
    out, spare = {}, 100
    for b in take.bodies:
        cat = b.meta.get("category")
        if cat not in HOT3D_OBJECTS:
            continue
        k = used.get(cat, 0)
        used[cat] = k + 1
        if k < len(HOT3D_OBJECTS[cat]):
            out[b.name] = HOT3D_OBJECTS[cat][k]
        else:
            out[b.name] = (spare, f"{HOT3D_OBJECTS[cat][0][1]}_{k}")
            spare += 1
    return out


def write_hot3d(out: Path, clips: int, seed: int, config: TakeConfig | None = None, *,
                progress: bool = True, first_clip_id: int = 1) -> dict:
    """Write ``clips`` synthetic HOT3D-Clips tars under ``out``; returns a summary."""
    import open3d as o3d

    if clips < 1:
        raise ValueError(f"--clips must be >= 1, got {clips}")
    cfg = replace(config or TakeConfig(), actions=1, towel_prob=0.0, hand_prob=config.hand_prob if config else 0.6)
    out = Path(out)
    definitions, models_info, ids = {}, {}, []
    for n in tqdm(range(clips), desc="synth hot3d clips", disable=not progress):
        clip_id = first_clip_id + n
        rng = np.random.default_rng([seed, 7, n])
        take = sample_take(int(rng.integers(2**31)), cfg, allow_pot=False)
        bop = _assign_bop_ids(take)
        for b in take.bodies:
            if b.name in bop and bop[b.name][0] not in models_info:
                mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(b.vertices),
                                                 o3d.utility.Vector3iVector(b.triangles))
                path = out / "object_models" / f"obj_{bop[b.name][0]:06d}.glb"
                path.parent.mkdir(parents=True, exist_ok=True)
                if not path.exists():
                    o3d.io.write_triangle_mesh(str(path), mesh)
                lo, hi = b.vertices.min(0), b.vertices.max(0)
                models_info[str(bop[b.name][0])] = {
                    "name": bop[b.name][1], "diameter": float(np.linalg.norm(hi - lo)), "units": "m",
                    **{f"min_{a}": float(lo[i]) for i, a in enumerate("xyz")},
                    **{f"size_{a}": float(hi[i] - lo[i]) for i, a in enumerate("xyz")}}
        seq = f"P{1 + n % 9:04d}_{rng.bytes(4).hex()}"
        stamps = [EPOCH_NS + n * 10**12 + round(i * 1e9 / cfg.fps) for i in range(take.n_frames)]
        definitions[str(clip_id)] = {"sequence_id": seq, "device": "Aria",
                                     "per_frame_timestamps_ns": [{STREAM: s} for s in stamps]}
        _write_clip_tar(out, clip_id, take, bop, seq, stamps, progress)
        ids.append(clip_id)
    write_json(out / "models_info.json", models_info)
    write_json(out / "clip_definitions.json", definitions)
    quest = [first_clip_id + clips]  # listed, no tar: a Quest 3 clip (mono cameras only) the readers must skip
    write_json(out / "clip_splits.json", {"train": {"Aria": ids, "Quest3": quest},
                                          "test_bop": {"Aria": [], "Quest3": []}})
    return {"clips": ids}


def _write_clip_tar(out, clip_id, take, bop, seq, stamps, progress) -> None:
    c = take.config
    params = aria.rgb_params(c.width)
    calib = {"label": "camera-rgb", "stream_id": STREAM, "serial_number": "synthetic-0001",
             "image_width": c.width, "image_height": c.height,
             "projection_model_type": "CameraModelType.FISHEYE624", "projection_params": params.tolist(),
             "T_device_from_camera": _pose_dict(aria.T_DEVICE_RGB), "max_solid_angle": 1.0}
    renderer = Renderer(np.eye(3), c.width, c.height, ss=c.supersample, threads=c.threads, fisheye=params,
                        valid_radius=aria.RGB_VALID_RADIUS_1408 * c.width / 1408)
    sensor = aria.sensor_poses(take.camera)
    gt_root = out / "ground_truth" / f"clip-{clip_id:06d}"
    write_take_truth(gt_root, take, {"clip_id": clip_id, "bop_ids": {k: v[0] for k, v in bop.items()},
                                     "raw_camera": {"model": "FISHEYE624", "params": params.tolist(),
                                                    "image_orientation": "sensor", "width": c.width,
                                                    "height": c.height}}, sensor=sensor)
    tar = TarWriter(out / "train_aria" / f"clip-{clip_id:06d}.tar")
    try:
        for i in tqdm(range(take.n_frames), desc=f"render clip-{clip_id:06d}", leave=False, disable=not progress):
            frame = take.render(i, renderer, sensor[i])
            write_frame_truth(gt_root, i, frame)
            key = f"{i:06d}"
            tar.add(f"{key}.image_{STREAM}.jpg", jpeg_bytes(frame.rgb, JPEG_QUALITY))
            cams = {STREAM: {"calibration": calib, "T_world_from_camera": _pose_dict(sensor[i])}}
            tar.add(f"{key}.cameras.json", _js(cams))
            tar.add(f"{key}.objects.json", _js(_objects(take, bop, i, frame, sensor[i], params)))
            tar.add(f"{key}.info.json", _js({"device": "Aria", "image_timestamps_ns": {STREAM: stamps[i]},
                                             "participant_id": seq[:5], "ref_timestamp_ns": stamps[i],
                                             "sequence_id": seq}))
    finally:
        tar.close()


def _objects(take, bop, i, frame, T_world_sensor, params) -> dict:
    from egotraj_builders.readers.aria import fisheye624_project

    T_cw = np.linalg.inv(T_world_sensor)
    h, w = frame.instance.shape
    objs: dict[str, list] = {}
    for b in take.bodies:
        if b.name not in bop:
            continue
        bop_id, name = bop[b.name]
        T = take.poses[b.name][i]
        inst = {"object_bop_id": bop_id, "object_uid": str(10**12 + 1000 * bop_id + b.instance_id),
                "object_name": name, "T_world_from_object": _pose_dict(T)}
        mask = frame.instance == b.instance_id
        pc = ((T_cw @ T)[:3, :3] @ b.vertices.T + (T_cw @ T)[:3, 3:4]).T
        if mask.any() and np.all(pc[:, 2] > 0):
            uv = fisheye624_project(pc, params)
            inst["boxes_amodal"] = {STREAM: [float(uv[:, 0].min()), float(uv[:, 1].min()),
                                             float(uv[:, 0].max()), float(uv[:, 1].max())]}
            inst["masks_modal"] = {STREAM: {"height": h, "width": w, "rle": rle_encode(mask)}}
            inst["visibilities_modeled"] = {STREAM: 1.0}
        objs.setdefault(str(bop_id), []).append(inst)
    return objs


def _js(obj) -> bytes:
    import json

    return json.dumps(obj, sort_keys=True).encode()
