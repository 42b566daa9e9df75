"""Loading verifies the shards: no manifest, a bad manifest, a flipped bit, a copied shard, a stray member."""

from __future__ import annotations

import io
import shutil
import tarfile

import pytest

import egotraj_data
from egotraj_data.shards import ShardError, write_manifest


@pytest.fixture
def ds(tiny_dataset, tmp_path):
    root, _ = tiny_dataset
    dst = tmp_path / "ds"
    shutil.copytree(root, dst)
    return dst


def test_no_manifest_is_an_error_unless_verification_is_declined(ds):
    (ds / "manifest.json").unlink()
    with pytest.raises(ShardError, match=r"manifest.json: missing, so the shards cannot be verified"):
        egotraj_data.load(ds, split="train")
    with pytest.raises(ShardError, match=r"manifest\.json: missing"):
        list(egotraj_data.webdataset_pipeline(ds, split="train"))
    with pytest.warns(UserWarning, match="without checking the shards"):
        assert len(list(egotraj_data.webdataset_pipeline(ds, split="train", verify_checksums=False))) == 5


@pytest.mark.parametrize("content,match", [("{not json", "not a valid manifest"), ('{"files": [1]}', "needs 'files'"),
                                           ('{"files": {"data/train-00000.tar": {}}}', "needs 'files'")])
def test_an_invalid_manifest_is_named(ds, content, match):
    (ds / "manifest.json").write_text(content)
    with pytest.raises(ShardError, match=rf"manifest.json: .*{match}") as e:
        egotraj_data.load(ds, split="train")
    assert len(str(e.value).splitlines()) == 1


def test_a_flipped_bit_is_caught(ds):
    shard = sorted((ds / "data").glob("train-*.tar"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x10  # inside a payload: the tar still parses, a value changed
    shard.write_bytes(bytes(data))
    with pytest.raises(ShardError, match=f"{shard.name}: sha256 does not match"):
        list(egotraj_data.webdataset_pipeline(ds, split="train"))


def test_a_copied_shard_is_refused_listed_or_not(ds):
    src = sorted((ds / "data").glob("train-*.tar"))[0]
    shutil.copy(src, ds / "data" / "train-00099.tar")
    with pytest.raises(ShardError, match=r"train-00099\.tar: not listed in"):
        list(egotraj_data.webdataset_pipeline(ds, split="train"))
    write_manifest(ds)  # even a manifest that lists both does not make the samples count twice
    with pytest.raises(ShardError, match=r"train-00099.tar: sample key '.*' is also in .*train-00000.tar"):
        egotraj_data.load(ds, split="train")
    (ds / "data" / "train-00099.tar").unlink()
    with pytest.raises(ShardError, match=r"train-00099\.tar: listed in .* but missing"):
        egotraj_data.load(ds, split="train")


def test_a_stray_member_is_an_error_not_an_empty_record(ds):
    shard = sorted((ds / "data").glob("train-*.tar"))[0]
    with tarfile.open(shard, "a") as tar:
        info = tarfile.TarInfo("zz_stray.txt")
        info.size = 2
        tar.addfile(info, io.BytesIO(b"hi"))
    write_manifest(ds)
    with pytest.raises(ShardError, match=r"sample 'zz_stray' lacks member\(s\) \['meta.json'"):
        egotraj_data.load(ds, split="train")
    with pytest.raises(egotraj_data.SchemaError, match=r"sample 'zz_stray'.*meta.json.*missing"), pytest.warns(UserWarning):
        list(egotraj_data.webdataset_pipeline(ds, split="train", verify_checksums=False))


def test_symlink_members_are_refused(tmp_path):
    shard = tmp_path / "train-00000.tar"
    with tarfile.open(shard, "w") as tar:
        info = tarfile.TarInfo("a.meta.json")
        info.type, info.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(info)
    from egotraj_data.shards import iter_samples

    with pytest.raises(ShardError, match=r"member 'a.meta.json' is a link \(to '/etc/passwd'\)"):
        list(iter_samples(shard))
