"""Extraction accuracy against the synthetic world's exact ground truth, on tuning or held-out scenes.

Runs the pipeline (oracle mask, oracle depth, built-in LK tracker) on synthetic 448² clips and prints, per
depth-error level and camera mode, mean and worst clip: position ADE / FDE (cm), rotation GD (degrees),
camera rotation (degrees) and translation (cm) error, with the curation yield (kept / total) beside every
figure, and seconds per frame. Camera modes: ``given`` (true camera poses: isolates the object's motion)
and ``registration`` (end to end).

Protocols (seeds disjoint):
- ``tuning``: seeds 0.. in the tuning scene and depth-noise families, the clips every method choice of this
  project was made on;
- ``heldout``: seeds 1000.. in the held-out scene family (another room, clutter and object mix, tilted
  tables, objects on risers, symmetric objects turned about their axis: ``synthetic/heldout.py``) and the
  held-out noise family (``synthetic/noise.py``). No method choice may be made on it: report it as it comes.

Symmetric objects (cans, bottles, bowls): GD is also split into the part about the object's symmetry axis
(unobservable from shape; only texture shows it) and the rest ("GD obs"), and the position error is also taken
at the object's axis ("ADE obs"): the trajectory's point, the centroid of the first frame's visible points, lies
off the axis, so an error in that turn moves it.

Sources: ``clip`` (default) renders the synthetic clip layout (the take's own pinhole camera, JPEG frames, one
action). ``egoexo4d`` renders, per seed, a raw Ego-Exo4D root of one take in the release's formats (Aria's
FISHEYE624 lens on the sideways sensor, an MP4, MPS ``closed_loop_trajectory.csv`` and
``online_calibration.jsonl``, ``timesync.csv``) and reads it as a build does: the reader undistorts and
windows the frames, the cameras come from MPS (``given``) or registration, and the sidecar's depth and
instances are mapped into the reader's pixels for the oracle backends only. One run per description of the
take; its truth comes from the sidecar (``Sidecar.trajectory``).

Run: ``python benchmarks/extraction_accuracy.py --protocol heldout --clips 20 --levels 0 0.01 0.02 0.05
--jobs 2 --workdir /tmp/acc [--source egoexo4d]``, or ``--protocol tuning --set list`` for a named tuning seed
list (``TUNING_SETS``: ``list``, ``spoons-knives``, ``flips``). Per-run results are cached in the workdir, keyed
by the seed, level, mode, preset and ``--override`` (not by the code: use a fresh workdir after a change), so a
stopped run resumes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from egotraj_builders.clip_dir import read_clip
from egotraj_builders.config import load_config
from egotraj_builders.pipeline import extract
from egotraj_builders.synthetic.clip_layout import write_clip
from egotraj_builders.synthetic.io import VIDEO_CODECS
from egotraj_builders.synthetic.noise import MonocularDepthNoise
from egotraj_builders.synthetic.world import TakeConfig
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from egotraj_data import geometry as G

FIRST_SEED = {"tuning": 0, "heldout": 1000}
TUNING_SETS = {  # named tuning seed lists (clip layout) that benchmarks/README.md's tables refer to
    # the tuning clip list: seeds 0-11, eight symmetric objects turned about their axis (stop 22), and the other
    # 13 seeds below 150 whose clip holds a sphere (stop 28)
    "list": [*range(12), 40, 55, 62, 78, 102, 107, 125, 133, 17, 18, 24, 44, 45, 50, 56, 68, 97, 114, 116, 121, 128],
    # the 12 seeds below 600 whose clip turns a spoon or a knife (stop 29)
    "spoons-knives": [42, 76, 111, 124, 153, 246, 261, 284, 92, 274, 342, 431],
    # the 19 seeds below 400 whose clip flips an object, and 6 that shake a bottle, cup, flask, jar or mug (stop 36)
    "flips": [26, 29, 38, 43, 53, 108, 113, 130, 151, 152, 161, 165, 202, 204, 292, 298, 341, 373, 384,
              39, 126, 184, 201, 215, 241],
}
KEYS = ("ade_cm", "ade_obs_cm", "fde_cm", "first_cm", "gd_deg", "gd_obs_deg", "cam_rot_deg", "cam_trans_cm")


def twist_swing_deg(R_est: np.ndarray, R_gt: np.ndarray, axis0: np.ndarray) -> tuple[float, float]:
    """Mean rotation error (degrees) about the symmetry axis (twist) and off it (swing).

    ``R_*`` (T, 3, 3) rotations in first-frame camera coordinates; ``axis0`` the axis at t = 0, same frame.
    """
    E = Rotation.from_matrix(R_est @ np.transpose(R_gt, (0, 2, 1)))
    q = E.as_quat()  # x, y, z, w
    axes = R_gt @ (axis0 / np.linalg.norm(axis0))  # the axis at t, where the error acts
    proj = np.einsum("ti,ti->t", q[:, :3], axes)
    twist = 2 * np.arctan2(np.abs(proj), np.abs(q[:, 3]))
    tw = Rotation.from_rotvec((np.sign(proj * q[:, 3]) * twist)[:, None] * axes)
    swing = (E * tw.inv()).magnitude()
    return float(np.degrees(twist.mean())), float(np.degrees(swing.mean()))


def errors(res, gt) -> dict:
    """Per-clip errors of an extraction ``res`` against the ground truth dict ``gt``."""
    d = np.linalg.norm(res.positions - np.asarray(gt["positions"]), axis=1)
    R_est, R_gt = G.rotvec_to_matrix(res.rotvecs), G.rotvec_to_matrix(np.asarray(gt["rotvecs"]))
    gd = G.geodesic_angle(R_est, R_gt)
    cp = np.asarray(gt["camera_poses"])
    ct = np.linalg.norm(res.camera_poses[:, :3, 3] - cp[:, :3, 3], axis=1)
    cr = G.geodesic_angle(res.camera_poses[:, :3, :3], cp[:, :3, :3])
    out = {"ade_cm": 100 * d.mean(), "fde_cm": 100 * d[-1], "first_cm": 100 * d[0], "gd_deg": np.degrees(gd.mean()),
           "cam_rot_deg": np.degrees(cr.mean()), "cam_trans_cm": 100 * ct.mean()}
    if gt.get("symmetric"):
        out["gd_about_axis_deg"], out["gd_off_axis_deg"] = twist_swing_deg(R_est, R_gt, np.asarray(gt["symmetry_axis"]))
        out["ade_axis_cm"] = 100 * axis_point_errors(res.positions, R_est, gt).mean()
    out["gd_claim_deg"] = claimed_gd_deg(res, R_est, R_gt, np.degrees(gd.mean()))
    return {k: float(v) for k, v in out.items()}


CLAIM_SILENT_DEG = 10.0  # a kept run whose sample claims a rotation this far off is counted as a silent error


def claimed_gd_deg(res, R_est: np.ndarray, R_gt: np.ndarray, gd_deg: float) -> float:
    """Mean rotation error (degrees) of what the sample's ``quality`` mark says is measured.

    ``ok``: all of it (``gd_deg``); ``axis_symmetric``: all but the turn about the axis the sample names (its own
    axis, not the truth's: a mark on the wrong axis claims the turn it hides); ``spherical``: nothing (NaN). GD obs
    leaves out a truly symmetric object's turn whatever the mark; this is what a user of the sample is told.
    """
    mark = getattr(res.symmetry, "quality", "ok")  # no symmetry test ran: as "ok"
    if mark == "spherical":
        return float("nan")
    if mark == "axis_symmetric":
        return twist_swing_deg(R_est, R_gt, np.asarray(res.symmetry.axis, float))[1]
    return float(gd_deg)


def axis_point_errors(positions: np.ndarray, R_est: np.ndarray, gt: dict) -> np.ndarray:
    """(T,) metres: position error of the point of a symmetric object's axis nearest the first-frame centroid.

    A turn about the axis moves the centroid of the visible points (off the axis, towards the camera) but not
    the axis, so this is the position error with the unobservable turn's share left out. Both motions are
    taken as ``p(t) = M(t) c0``: ``M(t) a0 = p(t) + R(t) (a0 - c0)``.
    """
    cam0, obj0 = np.asarray(gt["T_world_camera"][0]), np.asarray(gt["T_world_object"][0])
    origin = (np.linalg.inv(cam0) @ obj0)[:3, 3]  # the object's frame origin, on its axis (first-frame camera)
    axis = np.asarray(gt["symmetry_axis"]) / np.linalg.norm(gt["symmetry_axis"])
    c0 = np.asarray(gt["positions"][0])
    a0 = origin + axis * float(axis @ (c0 - origin))
    R_gt = G.rotvec_to_matrix(np.asarray(gt["rotvecs"]))
    est = positions + R_est @ (a0 - c0)
    true = np.asarray(gt["positions"]) + R_gt @ (a0 - c0)
    return np.linalg.norm(est - true, axis=1)


def run_one(job: tuple) -> list[dict]:
    """One (clip or raw take, level, mode) run: render if needed, extract, score; cached as JSON in the workdir."""
    import open3d as o3d

    o3d.utility.set_max_threads(1)  # one core, and deterministic (threaded reductions are not)
    work, source, protocol, seed, size, level, mode, preset, extra, lead_in, codec = job
    tag = hashlib.sha256(json.dumps(extra, sort_keys=True).encode()).hexdigest()[:8] if extra else ""
    lead = f"-lead{lead_in:g}" if lead_in and source == "clip" else ""
    name = f"{protocol}-{seed}" if source == "clip" else \
        f"{source}{'' if codec == 'mp4v' else '-' + codec}-{protocol}-{seed}"
    cache = Path(work) / "runs" / f"{name}-{level:g}-{mode}-{preset}{lead}{tag and '-' + tag}.json"
    if cache.exists():
        rows = json.loads(cache.read_text())
        return rows if isinstance(rows, list) else [rows]
    depth = {"backend": "oracle", "params": {"noise_level": level, "seed": seed,
                                              "family": "heldout" if protocol == "heldout" else "tuning"}}
    over = {**extra, "depth": depth}
    if source == "clip":
        rows = clip_runs(Path(work), protocol, seed, size, mode, preset, over, lead_in)
    else:  # codec: the MP4's (--video-codec)
        rows = raw_runs(Path(work), protocol, seed, size, mode, preset, over, lead_in, codec)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(".tmp")
    tmp.write_text(json.dumps(rows))
    tmp.replace(cache)
    return rows


def _min(values) -> float | None:
    """The least of per-step ``values``, None where there are none."""
    return None if values is None or not len(values) else float(np.min(values))


def _median_measured(values) -> float | None:
    """The median of a run's per-step ``values`` over the steps measured (not NaN); None where none is."""
    v = np.asarray([] if values is None else values, float)
    v = v[~np.isnan(v)]
    return float(np.median(v)) if len(v) else None


def score(res, gt: dict, seed: int, n_frames: float, seconds: float) -> dict:
    """The benchmark's row for one extraction ``res`` against the ground truth dict ``gt``."""
    sc = res.quality.get("object_scale") or {}
    plane = res.quality.get("photometric_plane") or {}
    row = {"seed": seed, "verb": gt["verb"], "object_scale": sc.get("scale"), "object_scale_reason": sc.get("reason"),
           "object_scale_weight": sc.get("weight"),
           "depth_scale": res.quality.get("depth_scale"), "plane_disagreement": plane.get("disagreement"),
           "plane_change": plane.get("change"), "min_in_view": _min(res.quality.get("in_view")),
           "category": gt.get("category"), "symmetric": bool(gt.get("symmetric")), "s_per_frame": seconds / n_frames,
           "n_frames": n_frames, "kept": res.positions is not None and res.dropped is None,
           "drop": None if res.dropped is None else f"{res.dropped.stage}: {res.dropped.reason}",
           "detected": None if res.symmetry is None else res.symmetry.quality,
           "turn_sd_deg": _median_measured(res.quality.get("turn_sd_deg"))}
    if res.positions is not None:
        row.update(errors(res, gt))
    R_gt = G.rotvec_to_matrix(np.asarray(gt["rotvecs"]))
    row["turn_deg"] = float(np.degrees(G.geodesic_angle(R_gt, np.eye(3)[None]).max()))  # the object's largest turn
    return row


def depth_tilt(res, depth: dict) -> dict:
    """The oracle depth error's tilt at the object (:meth:`MonocularDepthNoise.tilt`), a row's truth-side columns.

    Over the first-frame mask: its size at frame 0 (``depth_tilt``) and the most it changes from frame 0 in the
    clip (``depth_tilt_change``; dimensionless, 0.1 = 5.7°); None without a mask. ``depth``: the depth override.
    """
    p = depth["params"]  # run_one sets all three
    if res.mask is None or res.clip is None:
        return {"depth_tilt": None, "depth_tilt_change": None}
    noise = MonocularDepthNoise(p["noise_level"], res.mask.shape, p["seed"], family=p["family"])
    tilts = np.array([noise.tilt(int(f), res.mask, res.clip.K) for f in res.clip.frames])
    return {"depth_tilt": float(np.linalg.norm(tilts[0])),
            "depth_tilt_change": float(np.linalg.norm(tilts - tilts[0], axis=1).max())}


def clip_runs(work: Path, protocol: str, seed: int, size: int, mode: str, preset: str, over: dict,
              lead_in: float) -> list[dict]:
    """The synthetic clip layout (pinhole frames, the take's own camera): one clip of one action."""
    lead = f"-lead{lead_in:g}" if lead_in else ""
    d = work / f"{protocol}-clip{seed}{lead}"
    if not (d / "ground_truth.json").exists():
        write_clip(d, seed, TakeConfig(width=size, height=size, scene=protocol), lead_in_s=lead_in, source_frames=True,
                   progress=False)
    gt = json.loads((d / "ground_truth.json").read_text())
    clip = read_clip(d)
    if mode == "given":
        clip = replace(clip, T_world_camera=np.asarray(gt["camera_poses"]))
        if clip.lead_in is not None:  # the lead-in's true poses, in the same (first action frame's) world
            clip = replace(clip, lead_in=replace(clip.lead_in, T_world_camera=np.asarray(gt["lead_in_camera_poses"])))
        over["camera"] = {"backend": "given"}
    t0 = time.perf_counter()
    res = extract(clip, load_config(preset, over))
    return [{**score(res, gt, seed, clip.n_frames, time.perf_counter() - t0), **depth_tilt(res, over["depth"])}]


def raw_runs(work: Path, protocol: str, seed: int, size: int, mode: str, preset: str, over: dict,
             lead_in: float, codec: str = "mp4v") -> list[dict]:
    """A raw Ego-Exo4D root of one take, read as a build reads it: one run per description.

    The take is rendered through Aria's fisheye into an MP4 with MPS poses and ``timesync.csv``; the reader
    undistorts, windows (t ± 2 s) and times the frames, and the sidecar's depth and instances are mapped
    into its pixels for the oracle backends, as a build does (``builders/build.py``). ``given``: the
    cameras from MPS; ``registration``: estimated. The lead-in comes from the window (``lead_in_s`` of the
    preset), not from ``lead_in``. ``codec``: the MP4's (``TakeConfig.video_codec``); a take in another codec
    than ``mp4v`` is rendered to its own directory.
    """
    from egotraj_builders.build import BuildConfig, attach_truth, pipeline_config
    from egotraj_builders.readers.egoexo4d import EgoExo4DReader
    from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d
    from egotraj_builders.synthetic.sidecar import Sidecar

    d = work / f"{protocol}-egoexo4d{seed}{'' if codec == 'mp4v' else '-' + codec}"
    if not (d / "takes.json").exists():
        tmp = work / f".{d.name}.{os.getpid()}.tmp"  # another process may render the same take
        write_egoexo4d(tmp, 1, seed, TakeConfig(width=size, height=size, scene=protocol, video_codec=codec),
                       progress=False)
        try:
            tmp.rename(d)
        except OSError:  # it did first: same bytes
            shutil.rmtree(tmp)
    reader = EgoExo4DReader(d)
    over["camera"] = {"backend": "given" if mode == "given" else "registration"}
    pcfg = pipeline_config(BuildConfig(preset=preset, overrides=over), reader, sidecar=True)
    rows = []
    for task in [t for tasks in reader._split_generators().values() for t in tasks]:
        clip = attach_truth(reader.load_clip(task), task, reader)
        sc = Sidecar(task.sidecar)
        action = sc.action_near(task.timestamp)
        t0 = time.perf_counter()
        res = extract(clip, pcfg)
        seconds = time.perf_counter() - t0
        rows.append({**score(res, sc.trajectory(res.clip, action), seed, res.clip.n_frames, seconds), "key": task.key,
                     **depth_tilt(res, over["depth"])})
    return rows


TILT_SPLIT = 0.1  # (depth_tilt + depth_tilt_change) x sin(turn) from which the depth's tilt swings a rotation (stop 47)


def tilt_split(ok: list[dict]) -> dict | None:
    """GD obs of kept runs, split by how far the depth error's tilt can swing their rotation (benchmarks/README.md).

    The measure: ``(depth_tilt + depth_tilt_change) * sin(min(turn_deg, 90°))``, below and from ``TILT_SPLIT``;
    ``{"low" | "high": {"n", "gd_obs_deg", "worst_gd_obs_deg"}}``, None where no row has the columns.
    """
    rs = [r for r in ok if r.get("depth_tilt") is not None and r.get("turn_deg") is not None]
    if not rs:
        return None
    x = np.array([(r["depth_tilt"] + r["depth_tilt_change"]) * np.sin(np.radians(min(r["turn_deg"], 90.0)))
                  for r in rs])
    e = np.array([r["gd_obs_deg"] for r in rs])
    return {name: {"n": int(k.sum()), "gd_obs_deg": float(e[k].mean()) if k.any() else float("nan"),
                   "worst_gd_obs_deg": float(e[k].max()) if k.any() else float("nan")}
            for name, k in (("low", x < TILT_SPLIT), ("high", x >= TILT_SPLIT))}


TURN_SD_SPLIT = (0.3, 1.0)  # degrees: the bins of a run's median turn_sd_deg (the record's), chosen a priori


def turn_sd_split(ok: list[dict]) -> list[dict]:
    """Claimed GD of kept runs binned by their median ``turn_sd_deg`` (under 0.3°, 0.3-1°, from 1°; not measured)."""
    edges = (0.0, *TURN_SD_SPLIT, np.inf)
    rs = [r for r in ok if np.isfinite(r.get("gd_claim_deg", float("nan")))]
    bins = [[r for r in rs if r.get("turn_sd_deg") is not None and lo <= r["turn_sd_deg"] < hi]
            for lo, hi in zip(edges[:-1], edges[1:])] + [[r for r in rs if r.get("turn_sd_deg") is None]]
    return [{"n": len(b), "gd_deg": float(np.mean([r["gd_claim_deg"] for r in b])) if b else float("nan"),
             "worst_gd_deg": float(np.max([r["gd_claim_deg"] for r in b])) if b else float("nan")} for b in bins]


def summarise(rs: list[dict]) -> dict:
    """Mean and worst clip over the kept clips, the yield, and the symmetric clips' split."""
    ok = [{**r, "gd_obs_deg": r.get("gd_off_axis_deg", r.get("gd_deg")), "ade_obs_cm": r.get("ade_axis_cm", r.get("ade_cm"))}
          for r in rs if r["kept"]]
    out = {"yield": f"{len(ok)}/{len(rs)}", "s_per_frame": float(np.mean([r["s_per_frame"] for r in rs]))}
    for k in KEYS:
        v = [r[k] for r in ok]
        out[k] = float(np.mean(v)) if v else float("nan")
        out[f"worst_{k}"] = float(np.max(v)) if v else float("nan")
    marked = [r for r in ok if r.get("detected") not in (None, "ok")]
    out["marked"] = {"symmetric": sum(r["symmetric"] for r in marked), "other": sum(not r["symmetric"] for r in marked),
                     "missed": sum(r["symmetric"] and r.get("detected") == "ok" for r in ok)}
    out["tilt_split"], out["turn_sd_split"] = tilt_split(ok), turn_sd_split(ok)
    claims = [r["gd_claim_deg"] for r in ok if np.isfinite(r.get("gd_claim_deg", float("nan")))]
    out["claimed"] = {"n": len(claims), "gd_deg": float(np.mean(claims)) if claims else float("nan"),
                      "worst_gd_deg": float(np.max(claims)) if claims else float("nan"),
                      "silent": int(sum(c > CLAIM_SILENT_DEG for c in claims))}
    sym = [r for r in ok if "gd_about_axis_deg" in r]
    if sym:
        out["symmetric"] = {"n": len(sym), "gd_deg": float(np.mean([r["gd_deg"] for r in sym])),
                            "about_axis_deg": float(np.mean([r["gd_about_axis_deg"] for r in sym])),
                            "off_axis_deg": float(np.mean([r["gd_off_axis_deg"] for r in sym])),
                            "ade_cm": float(np.mean([r["ade_cm"] for r in sym])),
                            "ade_axis_cm": float(np.mean([r["ade_axis_cm"] for r in sym]))}
    return out


def _ranges(seeds: list[int]) -> str:
    """'0-11, 40, 55' for a sorted list of seeds."""
    out, start = [], None
    for i, s in enumerate(seeds):
        start = s if start is None else start
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            out.append(f"{start}-{s}" if s > start else f"{s}")
            start = None
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--protocol", choices=sorted(FIRST_SEED), default="tuning")
    ap.add_argument("--source", choices=("clip", "egoexo4d"), default="clip", help="clip: the synthetic clip layout "
                    "(pinhole, the take's camera); egoexo4d: a raw root in the release's format per seed (fisheye MP4, "
                    "MPS poses, timesync), read by the build's reader, one run per description")
    ap.add_argument("--video-codec", choices=tuple(VIDEO_CODECS), default="mp4v", help="egoexo4d: the MP4's codec, "
                    "mp4v (lossy, as the release's video is) or ffv1 (lossless: what the codec costs the methods)")
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="these seeds instead of the protocol's first")
    ap.add_argument("--set", choices=sorted(TUNING_SETS), default=None, help="a named tuning seed list instead "
                    "(--protocol tuning): " + ", ".join(f"{k} ({len(v)} seeds)" for k, v in TUNING_SETS.items()))
    ap.add_argument("--override", type=json.loads, default={}, help='pipeline overrides, JSON: \'{"motion": '
                    '{"backend": "tracks", "params": {"consistency_px": 2}}}\'')
    ap.add_argument("--size", type=int, default=448)
    ap.add_argument("--levels", type=float, nargs="+", default=[0.0, 0.02], help="depth error levels (0.02 = 2 %%)")
    ap.add_argument("--modes", nargs="+", choices=("given", "registration"), default=["given", "registration"])
    ap.add_argument("--preset", default="egotraj")
    ap.add_argument("--lead-in", type=float, default=0.5, help="seconds of frames before the action, the object at "
                    "rest (the object's own depth scale is measured there with given cameras); 0: none")
    ap.add_argument("--jobs", type=int, default=1, help="processes, one core each")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="egotraj-acc-"))
    if args.video_codec != "mp4v" and args.source == "clip":
        raise SystemExit("--video-codec is the raw takes' MP4 (--source egoexo4d); the clip layout stores frames")
    if args.set and (args.seeds or args.protocol != "tuning"):
        raise SystemExit("--set names tuning seeds: use it with --protocol tuning and without --seeds")
    first = FIRST_SEED[args.protocol]
    seeds = args.seeds or (TUNING_SETS[args.set] if args.set else list(range(first, first + args.clips)))
    if args.protocol == "tuning" and max(seeds) >= FIRST_SEED["heldout"]:
        raise SystemExit(f"tuning seeds must be below {FIRST_SEED['heldout']} (the held-out seeds)")
    jobs = [(str(work), args.source, args.protocol, s, args.size, lv, m, args.preset, args.override, args.lead_in,
             args.video_codec)
            for lv in args.levels for m in args.modes for s in seeds]  # seeds inner: runs at once are on other clips
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(tqdm(pool.map(run_one, jobs), total=len(jobs), desc="extract"))
    rows: dict[tuple, list] = {}
    for job, rs in zip(jobs, results):
        rows.setdefault((job[5], job[6]), []).extend(rs)
    label = "held out (no method choice made on these)" if args.protocol == "heldout" else "tuning seeds"
    what = "clips" if args.source == "clip" else \
        f"raw Ego-Exo4D takes (fisheye MP4 in {args.video_codec}, MPS; a run per description)"
    lead = f"lead-in {args.lead_in:g} s" if args.source == "clip" else "the window's lead-in"
    print(f"{args.protocol}: {len(seeds)} {what} (seeds {_ranges(seeds)}, {label}) at {args.size}², preset "
          f"{args.preset}{' + ' + json.dumps(args.override) if args.override else ''}, {lead}, "
          "one core per run; "
          "mean / worst clip over the clips curation keeps")
    print("GD obs: GD with a symmetric object's turn about its axis left out (the part its shape shows); ADE obs: "
          "a symmetric object's position error taken at its axis (which that turn does not move)")
    print(f"{'depth':<12}{'cameras':<14}{'ADE cm':>12}{'ADE obs':>12}{'FDE cm':>12}{'first cm':>12}{'GD deg':>12}{'GD obs':>12}{'cam deg':>12}"
          f"{'cam cm':>12}{'s/frame':>9}{'yield':>8}")
    out = {}
    for (level, mode), rs in sorted(rows.items()):
        s = summarise(rs)
        depth = "exact" if level == 0 else f"noisy {100 * level:g}%"
        cells = "".join(f"{s[k]:6.2f}/{s['worst_' + k]:<5.2f}" for k in KEYS)
        print(f"{depth:<12}{mode:<14}{cells}{s['s_per_frame']:9.2f}{s['yield']:>8}")
        if "symmetric" in s:
            y = s["symmetric"]
            m = s["marked"]
            print(f"{'':<24}symmetric objects ({y['n']}): GD {y['gd_deg']:.2f}, of it about the axis "
                  f"{y['about_axis_deg']:.2f} (unobservable from shape), off it {y['off_axis_deg']:.2f}; "
                  f"quality field marks {m['symmetric']} of them (misses {m['missed']}) and {m['other']} others; ADE "
                  f"{y['ade_cm']:.2f} cm, at the axis {y['ade_axis_cm']:.2f}")
        c = s["claimed"]
        if c["n"]:
            print(f"{'':<24}GD of what the samples' quality marks claim ({c['n']} runs, spheres claim none): "
                  f"{c['gd_deg']:.2f} / {c['worst_gd_deg']:.2f}; {c['silent']} kept runs claim a rotation more than "
                  f"{CLAIM_SILENT_DEG:g}° off")
            cells = ", ".join(f"{name} {b['gd_deg']:.2f} / {b['worst_gd_deg']:.2f} ({b['n']})" for name, b in
                              zip(("under 0.3°", "0.3-1°", "from 1°", "not measured"), s["turn_sd_split"]) if b["n"])
            print(f"{'':<24}that GD by the samples' turn_sd_deg (median step): {cells}")
        split = s["tilt_split"]
        if split and split["high"]["n"]:
            lo, hi = split["low"], split["high"]
            print(f"{'':<24}GD obs where the depth's tilt x sin(turn) is under {TILT_SPLIT:g}: {lo['gd_obs_deg']:.2f} / "
                  f"{lo['worst_gd_obs_deg']:.2f} ({lo['n']} runs); from it: {hi['gd_obs_deg']:.2f} / "
                  f"{hi['worst_gd_obs_deg']:.2f} ({hi['n']})")
        out[f"{depth}/{mode}"] = {"summary": s, "clips": rs}
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
