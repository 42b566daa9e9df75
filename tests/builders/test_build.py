"""Building the dataset from synthetic raw roots: outputs against truth, card, stats, resume, executors."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.build import build

import egotraj_data
from egotraj_data.records import from_sample
from egotraj_data.shards import iter_samples
from tests.builders.conftest import build_config

CFG = build_config()


def shard_bytes(root: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((root / "data").glob("*.tar"))}


def all_records(root: Path) -> list[dict]:
    return [from_sample(s) for p in sorted((root / "data").glob("*.tar")) for s in iter_samples(p)]


def true_motion(cam: np.ndarray, obj: np.ndarray, c0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and rotation matrices of the object in the first camera, written out from world poses."""
    first = np.linalg.inv(cam[0])
    M = np.stack([first @ obj[t] @ np.linalg.inv(obj[0]) @ cam[0] for t in range(len(cam))])
    return M[:, :3, :3] @ c0 + M[:, :3, 3], M[:, :3, :3]


def sidecar(root: Path, rec: dict):
    gt = json.loads((root / "gt.json").read_text())
    with np.load(root / "poses.npz") as z:
        cam, objs = z["camera"][rec["frame_indices"]], z["objects"][rec["frame_indices"]]
    act = min(gt["actions"], key=lambda a: abs(a["start_s"] - rec["start_s"]))
    body = next(i for i, x in enumerate(gt["instances"]) if x["name"] == act["body"])
    return act, cam, objs[:, body]


def test_build_outputs_and_records_against_truth(dataset, raw):
    out, summary = dataset
    assert {"README.md", "stats.json", "manifest.json", "failures.jsonl"} <= {p.name for p in out.iterdir()}
    recs = all_records(out)
    assert {r["split"] for r in recs} >= {"train", "test"}
    n_fail = len((out / "failures.jsonl").read_text().splitlines())
    assert n_fail == summary["failures"]
    ee_errs = []
    for r in recs:
        egotraj_data.validate(r)
        b = json.loads(r["backends"])
        if r["source"] == "hot3d":
            act, cam, obj = sidecar(raw / "h" / "ground_truth" / "clip-000001", r)
            assert b["motion"] == "given" and b["camera"] == "given" and b["describe"] == "oracle"
            pos, R = true_motion(cam, obj, r["positions"][0].astype(float))
            np.testing.assert_allclose(r["positions"], pos, atol=1e-4)
            np.testing.assert_allclose(egotraj_data.geometry.rotvec_to_matrix(r["rotvecs"].astype(float)), R, atol=1e-4)
            np.testing.assert_allclose(r["camera_poses"], np.linalg.inv(cam[0]) @ cam, atol=1e-4)
        else:
            assert b["depth"] == "oracle" and b["segment"] == "oracle" and b["motion"] == "tracks"
            assert b["camera"] == "given"  # the take has MPS poses: the default camera takes them, not registration
            take = r["key"].split("_")[1]
            sc = next(p for p in (raw / "ee" / "ground_truth").iterdir() if p.name.replace("_", "-") == take)
            act, cam, obj = sidecar(sc, r)
            pos, _ = true_motion(cam, obj, r["positions"][0].astype(float))
            ee_errs.append(np.linalg.norm(r["positions"] - pos, axis=1).mean())
            np.testing.assert_allclose(r["camera_poses"], np.linalg.inv(cam[0]) @ cam, atol=1e-4)  # MPS, interpolated
            np.testing.assert_array_equal(r["reg_fitness"], 1)
        assert act["text"] == r["action_description"]
    assert ee_errs and np.median(ee_errs) < 0.02, ee_errs  # 128² video: a loose bound


def test_card_and_stats(dataset):
    out, summary = dataset
    from datasets.utils.metadata import MetadataConfigs
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(out / "README.md")
    configs = MetadataConfigs.from_dataset_card_data(card.data)
    assert configs["default"]["data_files"][0]["path"].startswith("data/")
    infos = {i["config_name"]: i for i in card.data.dataset_info}
    assert set(infos) == {"default", "trajectories"}
    for info in infos.values():
        splits = {s["name"]: s for s in info["splits"]}
        for name, s in summary["splits"].items():
            assert splits[name]["num_examples"] == s["num_examples"]
    stats = json.loads((out / "stats.json").read_text())
    assert len(stats["splits"]["train"]["pose6d_rpy"]["q01"]) == 6
    man = json.loads((out / "manifest.json").read_text())
    assert set(man["files"]) == ({f"data/{p.name}" for p in (out / "data").glob("*.tar")}
                                 | {f"trajectories/{p.name}" for p in (out / "trajectories").glob("*.parquet")})


def test_failures_name_the_stage(dataset):
    out, _ = dataset
    for row in map(json.loads, (out / "failures.jsonl").read_text().splitlines()):
        assert row["stage"] in ("rigidity", "segment", "depth", "track", "camera", "motion") or "(" in row["stage"], row
        assert row["reason"] and row["key"]


def test_ray_executor_equals_local(raw, dataset, tmp_path):
    pytest.importorskip("ray", reason="install egotraj[ray]")
    out, _ = dataset
    build(tmp_path / "ray", hot3d=raw / "h", cfg=CFG, workers=2, executor="ray")  # the HOT3D clips: the test split
    test_split = {k: v for k, v in shard_bytes(out).items() if k.startswith("test-")}
    assert test_split and shard_bytes(tmp_path / "ray") == test_split
