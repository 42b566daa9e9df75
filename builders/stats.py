"""Dataset statistics, manifest, tables and plots.

Dataset statistics: ``stats.json`` (per-dimension, the tokenizer's bounds come from it),
``manifest.json`` (sha256 per shard), the paper's Tab. 1 and Tab. 6, and the appendix plots.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from egotraj_data.geometry import pose_6d
from egotraj_data.layout import DATA_DIR
from egotraj_data.records import from_sample
from egotraj_data.schema import META_MEMBER
from egotraj_data.shards import iter_samples

QUANTILES = (0.01, 0.05, 0.5, 0.95, 0.99)
TRAJ_DIMS = ("x", "y", "z", "roll", "pitch", "yaw")


def read_records(root: Path, *, want=None, members: set[str] | None = None, decode_images: bool = True) -> list[dict]:
    """Records of every split's shards, in shard order.

    ``want(key, meta)`` (``meta`` the decoded ``meta.json``) picks the samples to decode, ``members`` the
    shard members to decode (default: all).
    """
    out = []
    for p in sorted(root.glob(f"{DATA_DIR}/*.tar")):
        for s in iter_samples(p):
            if want is not None and not want(s["__key__"], json.loads(s[META_MEMBER])):
                continue
            if members is not None:
                s = {k: v for k, v in s.items() if k in members}
            out.append(from_sample(s, decode_images=decode_images))
    return out


def read_trajectories(root: Path) -> list[dict]:
    """Light records (no image decoding) of every split, from the shards."""
    return read_records(root, members={"__key__", META_MEMBER, "positions.npy", "rotvecs.npy"}, decode_images=False)


def _dim_stats(a: np.ndarray) -> dict:
    q = np.quantile(a, QUANTILES, axis=0)
    d = {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(), "std": a.std(0).tolist(),
         "count": int(len(a))}
    d.update({f"q{int(round(100 * qq)):02d}": q[i].tolist() for i, qq in enumerate(QUANTILES)})
    return d


def compute_stats(records: list[dict]) -> dict:
    """Per split, per-dimension mean, std, min, max and ``QUANTILES`` of positions, rotations, 6D poses, lengths."""
    stats: dict = {"splits": {}}
    for split in sorted({r["split"] for r in records}):
        rs = [r for r in records if r["split"] == split]
        pos = np.concatenate([r["positions"] for r in rs]).astype(np.float64)
        rv = np.concatenate([r["rotvecs"] for r in rs]).astype(np.float64)
        six = pose_6d(pos, rv)
        stats["splits"][split] = {"positions": _dim_stats(pos), "rotvecs": _dim_stats(rv),
                                  "pose6d_rpy": {"dims": list(TRAJ_DIMS), **_dim_stats(six)},
                                  "length": _dim_stats(np.array([[len(r["positions"])] for r in rs], float))}
    stats["backends"] = sorted({f"{k}={v}" for r in records for k, v in json.loads(r.get("backends", "{}")).items()})
    return stats


def write_stats(root: Path) -> dict:
    """Write ``stats.json`` of the dataset at ``root`` and return it."""
    records = read_trajectories(root)
    stats = compute_stats(records) if records else {"splits": {}}
    stats["sources"] = {"synthetic_sidecar": any("oracle" in b for b in stats.get("backends", []))}
    _write_json(root / "stats.json", stats)
    return stats


def _write_json(path: Path, obj) -> None:
    from egotraj_builders.work import atomic_write

    atomic_write(path, json.dumps(obj, indent=1, sort_keys=True).encode())


def table1(records: list[dict]) -> dict:
    """The paper's Tab. 1 columns: #descriptions, #verbs, #objects, #trajectories."""
    return {"descriptions": len({r["action_description"] for r in records}),
            "verbs": len({r["verb"] for r in records}), "objects": len({r["object_name"] for r in records}),
            "trajectories": len(records)}


def table6(records: list[dict]) -> dict:
    """The paper's Tab. 6: per scenario trajectories, frames, average frames per trajectory."""
    out = {}
    for sc in sorted({r["scenario"] for r in records}):
        rs = [r for r in records if r["scenario"] == sc]
        frames = sum(len(r["positions"]) for r in rs)
        out[sc] = {"trajectories": len(rs), "frames": frames, "avg_frames": frames / len(rs)}
    return out


def format_tables(records: list[dict]) -> str:
    """Tab. 1 and Tab. 6 as aligned text."""
    lines = ["Tab. 1 (per split)", f"{'split':<12}{'#AD':>8}{'#Verb':>8}{'#Object':>9}{'#Traj':>8}"]
    for split in ("train", "validation", "test"):
        rs = [r for r in records if r["split"] == split]
        if rs:
            t = table1(rs)
            lines.append(f"{split:<12}{t['descriptions']:>8}{t['verbs']:>8}{t['objects']:>9}{t['trajectories']:>8}")
    lines += ["", "Tab. 6 (per scenario)", f"{'scenario':<14}{'#Traj':>8}{'#Frames':>9}{'avg':>8}"]
    for sc, t in table6(records).items():
        lines.append(f"{sc:<14}{t['trajectories']:>8}{t['frames']:>9}{t['avg_frames']:>8.1f}")
    return "\n".join(lines)


def plot(records: list[dict], out_dir: Path) -> list[Path]:
    """Appendix figures: average displacement per trajectory, and per-element variation, per split."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    splits = [s for s in ("train", "validation", "test") if any(r["split"] == s for r in records)]
    paths = []
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for s in splits:
        disp = [float(np.linalg.norm(r["positions"] - r["positions"][0], axis=1).mean()) for r in records
                if r["split"] == s]
        ax.hist(disp, bins=30, alpha=0.6, label=f"{s} (n={len(disp)})", density=True)
    ax.set_xlabel("average displacement from the initial position (m)")
    ax.set_ylabel("density")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "displacement.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(2, 3, figsize=(10, 5.5))
    for s in splits:
        rs = [r for r in records if r["split"] == s]
        var = np.array([np.ptp(pose_6d(r["positions"], r["rotvecs"]), axis=0) for r in rs])
        for k, ax in enumerate(axes.ravel()):
            ax.hist(var[:, k], bins=25, alpha=0.6, label=s, density=True)
            ax.set_title(f"range of {TRAJ_DIMS[k]}" + (" (m)" if k < 3 else " (rad)"))
    axes[0, 0].legend()
    fig.tight_layout()
    paths.append(out_dir / "variation.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
