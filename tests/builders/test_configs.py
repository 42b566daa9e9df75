"""The two configs of a built dataset as users meet them: load_dataset offline, flat typed columns, pictures."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import egotraj_data
from egotraj_data.schema import FIELDS_BY_NAME, hf_features, hf_trajectory_features, member_names, trajectory_fields
from egotraj_data.shards import ShardError

TRAJ = ["positions", "rotvecs", "quaternions", "camera_poses", "init_bbox", "reg_fitness"]


def test_both_configs_load_offline_with_flat_typed_columns_and_the_same_samples(dataset):
    datasets = pytest.importorskip("datasets")
    out, _ = dataset
    web = datasets.load_dataset(str(out), cache_dir=str(out / ".hf"))
    flat = datasets.load_dataset(str(out), "trajectories", data_dir="trajectories", cache_dir=str(out / ".hf"))
    assert set(web) == set(flat) == {"train", "validation", "test"}
    want = [f.name for f in trajectory_fields()]
    for split in flat:
        assert flat[split].column_names == want
        assert flat[split].features == hf_trajectory_features()
        assert set(web[split].column_names) <= set(member_names())
        assert web[split].features == hf_features()
    t = flat["train"].with_format("numpy")
    assert t[0]["positions"].shape[1:] == (3,) and t[0]["positions"].dtype == np.float32
    assert t[0]["camera_poses"].shape[1:] == (4, 4) and t[0]["init_bbox"].shape == (8, 3)
    assert isinstance(flat["train"][0]["action_description"], str) and flat["train"][0]["action_description"]
    for split in flat:
        by_key = {r["__key__"]: r for r in web[split].with_format("numpy")}
        assert sorted(by_key) == sorted(flat[split]["key"])
        for row in flat[split].with_format("numpy"):
            w = by_key[row["key"]]
            np.testing.assert_array_equal(row["positions"], w["positions.npy"])
            np.testing.assert_array_equal(row["camera_poses"], w["camera_poses.npy"])
            assert row["action_description"] == w["meta.json"]["action_description"]


def test_load_gives_the_same_records_from_both_configs_map_and_streaming(dataset):
    out, _ = dataset
    full = {r["key"]: r for r in egotraj_data.load(out, split="train")}
    flat = egotraj_data.load(out, split="train", config="trajectories")
    stream = list(egotraj_data.load(out, split="train", config="trajectories", streaming=True))
    assert len(flat) == len(full) == len(stream)
    for rec in [*flat, *stream, *flat.batch(0, len(flat))]:
        assert "image" not in rec and "points" not in rec
        ref = full[rec["key"]]
        for name in (f.name for f in trajectory_fields()):
            if name not in ref:
                continue
            if isinstance(ref[name], np.ndarray):
                assert rec[name].dtype == ref[name].dtype and rec[name].shape == ref[name].shape, name
                np.testing.assert_array_equal(rec[name], ref[name])
            else:
                assert rec[name] == ref[name], name
    only = egotraj_data.load(out, split="test", config="trajectories", fields=["positions"])[0]
    assert set(only) <= {"key", "positions"} and only["positions"].shape[1] == 3
    with pytest.raises(KeyError, match="not in the 'trajectories' config"):
        egotraj_data.load(out, split="test", config="trajectories", fields=["image"])


def test_a_modified_parquet_file_is_refused(dataset, tmp_path):
    import shutil

    out, _ = dataset
    copy = tmp_path / "ds"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns(".work", ".hf"))
    f = copy / "trajectories" / "test-00000.parquet"
    f.write_bytes(f.read_bytes()[:-9] + b"corrupted")
    with pytest.raises(ShardError, match=r"test-00000\.parquet: sha256 does not match"):
        egotraj_data.load(copy, split="test", config="trajectories")
    egotraj_data.load(copy, split="test")  # the other config is untouched


def test_the_card_shows_a_picture_per_split_and_lists_both_configs(dataset):
    import yaml

    out, _ = dataset
    card = (out / "README.md").read_text()
    meta = yaml.safe_load(card.split("---")[1])
    assert [c["config_name"] for c in meta["configs"]] == ["default", "trajectories"]
    assert [i["config_name"] for i in meta["dataset_info"]] == ["default", "trajectories"]
    for split in ("train", "validation", "test"):
        assert f"![a {split} sample](plots/example_{split}.png)" in card
        assert (out / "plots" / f"example_{split}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| `fx` | `meta.json`[`fx`] | `fx` |" in card
    assert FIELDS_BY_NAME["image"].name not in [f.name for f in trajectory_fields()]


def test_viz_draws_the_motion_and_stats_a_gallery(dataset, tmp_path):
    out, _ = dataset
    rec = egotraj_data.load(out, split="train")[0]
    run = [sys.executable, "-m", "egotraj_data.cli"]
    subprocess.run([*run, "viz", str(out), "--key", rec["key"], "--out", str(tmp_path / "v.png"),
                    "--video", str(tmp_path / "v.gif")], check=True, capture_output=True)
    from PIL import Image

    with Image.open(tmp_path / "v.gif") as gif:
        assert gif.n_frames == len(rec["positions"])
    assert Image.open(tmp_path / "v.png").size[0] > 2 * rec["width"]  # the frame and the 3D panel
    res = subprocess.run([*run, "stats", str(out), "--plots", str(tmp_path / "plots")], check=True,
                         capture_output=True, text=True)
    assert (tmp_path / "plots" / "gallery_verbs.png").exists(), res.stdout


def test_overlay_draws_the_path_where_the_object_moves(dataset):
    from egotraj_builders.viz import overlay

    from egotraj_data.geometry import intrinsics_matrix, project

    out, _ = dataset
    rec = egotraj_data.load(out, split="train")[0]
    img = overlay(rec)
    changed = np.abs(img.astype(int) - rec["image"].astype(int)).sum(-1) > 30
    uv = project(rec["positions"].astype(float), intrinsics_matrix(rec["fx"], rec["fy"], rec["cx"], rec["cy"]))
    u, v = np.round(uv[-1]).astype(int)
    assert changed[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3].any()  # the path ends at the last centre
    assert changed.mean() < 0.2  # a drawing over the frame, not a new picture
