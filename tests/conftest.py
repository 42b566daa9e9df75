"""Shared fixtures: factories for trajectories and full schema records."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation


def make_record(T: int = 20, N: int = 64, seed: int = 0, **overrides) -> dict:
    """A schema-valid record with a smooth random trajectory (first-frame camera coordinates)."""
    rng = np.random.default_rng(seed)
    steps = np.linspace(0, 1, T)[:, None]
    positions = np.array([0.05, -0.02, 0.6]) + steps * rng.normal(0, 0.1, 3)
    rotvecs = steps * rng.normal(0, 0.5, 3)
    quats = Rotation.from_rotvec(rotvecs).as_quat(canonical=True)
    cam = np.tile(np.eye(4), (T, 1, 1))
    cam[:, :3, 3] = steps * [0.01, 0.0, 0.005]
    rec = {
        "key": f"synthetic_take{seed:03d}_000000", "source": "synthetic", "split": "train",
        "scenario": "Cooking", "take_uid": f"take{seed:03d}", "start_s": 1.0, "end_s": 1.0 + (T - 1) / 20,
        "fps": 20.0, "action_description": "C picks up the mug from the table.",
        "action_normalized": "picks up the mug from the table", "verb": "pick up", "object_name": "mug",
        "is_rigid": True, "fx": 300.0, "fy": 300.0, "cx": 223.5, "cy": 223.5, "width": 448, "height": 448,
        "image": b"\xff\xd8fakejpeg", "depth": np.full((4, 4), 600, np.uint16), "mask": np.ones((4, 4), np.uint8),
        "points": rng.normal(0, 0.02, (N, 6)).astype(np.float32),
        "positions": positions.astype(np.float32), "rotvecs": rotvecs.astype(np.float32),
        "quaternions": quats.astype(np.float32), "init_bbox": rng.normal(0, 0.05, (8, 3)).astype(np.float32),
        "camera_poses": cam.astype(np.float32), "reg_fitness": np.ones(T, np.float32),
        "reg_rmse": np.zeros(T, np.float32), "track_kept": np.ones(T, np.float32), "seg_score": 0.9,
        "pipeline_version": "0.1.0", "backends": '{"depth": "oracle"}', "params_hash": "0123456789abcdef",
    }
    rec.update(overrides)
    return rec


@pytest.fixture
def record_factory():
    return make_record


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def _encoded_images(rec: dict, seed: int) -> dict:
    """Real JPEG / PNG bytes (Pillow, a core dependency) for the image fields of a factory record."""
    import io

    from PIL import Image

    rng = np.random.default_rng(seed)

    def enc(arr, fmt, **kw):
        buf = io.BytesIO()
        Image.fromarray(arr).save(buf, format=fmt, **kw)
        return buf.getvalue()

    h, w = 12, 16
    return {"image": enc(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), "JPEG", quality=90),
            "depth": enc(rng.integers(300, 2000, (h, w)).astype(np.uint16), "PNG"),
            "mask": enc((rng.random((h, w)) > 0.7).astype(np.uint8) * 255, "PNG"), "width": w, "height": h}


def write_dataset(root, splits: dict[str, int], *, per_shard: int = 2, seed: int = 0) -> dict[str, dict]:
    """A dataset directory written with the core package only (no open3d / OpenCV): shards, manifest, card.

    Returns the records by key, as the loaders must give them back (images as encoded bytes).
    """
    import json
    import tarfile
    from pathlib import Path

    import yaml

    from egotraj_data.layout import card_metadata
    from egotraj_data.records import encode_member, to_sample
    from egotraj_data.shards import write_manifest

    root = Path(root)
    (root / "data").mkdir(parents=True, exist_ok=True)
    out, info = {}, {}
    k = 0
    for split, n in splits.items():
        recs = []
        for i in range(n):
            rec = make_record(T=10 + i % 5, seed=seed + k, split=split, key=f"synthetic_{split}_{i:04d}")
            rec.update(_encoded_images(rec, seed + k))
            recs.append(rec)
            out[rec["key"]] = rec
            k += 1
        for s in range(0, n, per_shard):
            path = root / "data" / f"{split}-{s // per_shard:05d}.tar"
            with tarfile.open(path, "w", format=tarfile.USTAR_FORMAT) as tar:
                for rec in recs[s : s + per_shard]:
                    for name, value in to_sample(rec).items():
                        if name == "__key__":
                            continue
                        data = encode_member(name, value)
                        ti = tarfile.TarInfo(f"{rec['key']}.{name}")
                        ti.size, ti.mtime, ti.mode = len(data), 0, 0o644
                        tar.addfile(ti, io_bytes(data))
        info[split] = {"num_examples": n, "num_bytes": sum(p.stat().st_size for p in (root / "data").glob(f"{split}-*"))}
    card = yaml.safe_dump({"license": "other", **card_metadata(info)}, sort_keys=False)
    (root / "README.md").write_text(f"---\n{card}---\n\n# test dataset\n")
    write_manifest(root)
    (root / "stats.json").write_text(json.dumps({"splits": {}}))
    return out


def io_bytes(data: bytes):
    import io

    return io.BytesIO(data)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A small dataset directory (train 5, validation 2, test 3) and its records by key, core-only."""
    root = tmp_path_factory.mktemp("tiny") / "egotraj"
    return root, write_dataset(root, {"train": 5, "validation": 2, "test": 3})
