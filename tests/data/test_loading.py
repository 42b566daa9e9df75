"""Loading a dataset directory with the core package alone: ``load``, ``webdataset_pipeline``, ``load_dataset``.

The fixture writes shards without open3d or OpenCV, so these tests run on ``pip install egotraj``.
"""

from __future__ import annotations

import io
import os
import pickle
import shutil
import tarfile

import numpy as np
import pytest

import egotraj_data
from egotraj_data.records import from_sample
from egotraj_data.shards import ShardError, iter_samples


def _same(rec: dict, ref: dict) -> None:
    for k, v in ref.items():
        if k in ("image", "depth", "mask"):
            continue
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(rec[k], v, err_msg=k)
        elif isinstance(v, float):
            assert rec[k] == pytest.approx(v, rel=1e-6), k
        else:
            assert rec[k] == v, k


def test_load_dataset_offline_roundtrip(tiny_dataset):
    import datasets

    root, refs = tiny_dataset
    ds = datasets.load_dataset(str(root), split="train")
    assert ds.features["positions.npy"].shape == (None, 3) and len(ds) == 5
    loaded = egotraj_data.load(root, split="train")
    streamed = list(egotraj_data.load(root, split="train", streaming=True))
    piped = list(egotraj_data.webdataset_pipeline(root, split="train"))
    assert len(loaded) == len(streamed) == len(piped) == 5
    for rec in [loaded[i] for i in range(len(loaded))] + streamed + piped:
        ref = refs[rec["key"]]
        assert set(rec) == set(ref)
        _same(rec, ref)
        assert rec["image"].shape == (12, 16, 3) and rec["depth"].dtype == np.uint16 and rec["mask"].dtype == bool
    assert {r["key"] for r in piped} == {k for k, r in refs.items() if r["split"] == "train"}


def test_splits_and_aliases(tiny_dataset):
    root, _ = tiny_dataset
    everything = egotraj_data.load(root)
    assert {k: len(v) for k, v in everything.items()} == {"train": 5, "validation": 2, "test": 3}
    assert len(egotraj_data.load(root, split="val")) == 2


def test_trajectory_only_fields(tiny_dataset):
    root, _ = tiny_dataset
    fields = ["positions", "rotvecs"]
    for rec in list(egotraj_data.webdataset_pipeline(root, split="train", fields=fields)) + [
            egotraj_data.load(root, split="train", fields=fields)[0]]:
        assert "image" not in rec and "points" not in rec and rec["positions"].shape[1] == 3
        assert rec["verb"]  # the scalars of meta.json come along
    with pytest.raises(KeyError, match="unknown field"):
        egotraj_data.load(root, split="train", fields=["positons"])


def _tar_with(members: dict[str, bytes], path):
    with tarfile.open(path, "w") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


class _Evil:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ.get('EGOTRAJ_PWNED', '/tmp/egotraj_pwned')}",))


def test_pickle_members_are_never_executed(tiny_dataset, tmp_path, monkeypatch):
    root, _ = tiny_dataset
    flag = tmp_path / "pwned"
    monkeypatch.setenv("EGOTRAJ_PWNED", str(flag))
    ds = tmp_path / "ds"
    shutil.copytree(root, ds)
    shard = sorted((ds / "data").glob("train-*.tar"))[0]
    members = {}
    for s in iter_samples(shard):
        for k, v in s.items():
            if not k.startswith("__"):
                members[f"{s['__key__']}.{k}"] = v
        members[f"{s['__key__']}.evil.pyd"] = pickle.dumps(_Evil())
        members[f"{s['__key__']}.evil.pickle"] = pickle.dumps(_Evil())
    _tar_with(members, shard)
    recs = list(egotraj_data.webdataset_pipeline(ds, split="train", verify_checksums=False))
    import datasets

    rows = list(datasets.load_dataset(str(ds), split="train"))
    assert recs and rows and not flag.exists()


@pytest.mark.parametrize("name", ["../x.json", "/x.json"])
def test_unsafe_member_names_are_rejected(tmp_path, name):
    shard = _tar_with({"a.meta.json": b"{}", name: b"{}"}, tmp_path / "train-00000.tar")
    with pytest.raises(ShardError, match=r"train-00000.tar: unsafe member name"):
        list(iter_samples(shard))


def test_corrupt_shard_error_names_the_shard(tiny_dataset, tmp_path):
    root, _ = tiny_dataset
    ds = tmp_path / "ds"
    shutil.copytree(root, ds)
    shard = sorted((ds / "data").glob("train-*.tar"))[0]
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 3])
    with pytest.raises(ShardError, match=f"{shard.name}: sha256 does not match"):
        egotraj_data.load(ds, split="train")
    with pytest.raises(ShardError, match=f"{shard.name}: corrupt"):
        list(egotraj_data.webdataset_pipeline(ds, split="train", verify_checksums=False))


def test_records_decode_without_opencv(tiny_dataset, monkeypatch):
    """The light install decodes images with Pillow."""
    import builtins

    root, refs = tiny_dataset
    real_import = builtins.__import__

    def no_cv2(name, *a, **kw):
        if name == "cv2":
            raise ImportError("no cv2 here")
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_cv2)
    s = next(iter_samples(sorted((root / "data").glob("test-*.tar"))[0]))
    rec = from_sample(s)
    assert rec["image"].shape == (12, 16, 3) and rec["mask"].dtype == bool
