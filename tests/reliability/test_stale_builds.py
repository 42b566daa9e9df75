"""Rebuilding into an existing ``--out``: a per-clip result is reused only while nothing it depends on changed."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.build import BuildConfig, BuildError, build

from egotraj_data.cli import main
from egotraj_data.records import from_sample
from egotraj_data.shards import iter_samples
from tests.reliability.conftest import BUILD_OVERRIDES, BUILD_READERS

CFG = BuildConfig(shard_maxcount=4, plots=False, readers=BUILD_READERS, overrides=BUILD_OVERRIDES)


def records(out):
    return {r["key"]: r for p in sorted((out / "data").glob("*.tar")) for r in map(from_sample, iter_samples(p))}


def counts(summary, source="egoexo4d"):
    return summary[source]["ok"] + summary[source]["failed"], summary[source]["reused"]


def test_an_edited_description_and_other_backends_are_recomputed(raw_copy, tmp_path):
    out = tmp_path / "ds"
    first = build(out, egoexo4d=raw_copy / "ee", cfg=CFG)
    n = sum(counts(first))
    assert n >= 1 and counts(build(out, egoexo4d=raw_copy / "ee", cfg=CFG)) == (0, n)  # nothing changed: reused
    ann_path = next((raw_copy / "ee" / "annotations").glob("*.json"))
    ann = json.loads(ann_path.read_text())
    take_anns = next(iter(ann["annotations"].values()))
    accepted = next(a for a in take_anns if not a["rejected"])
    d = next(d for d in accepted["descriptions"] if d.get("subject", d.get("narration_subject")) == "C"
             and d["text"].startswith("C ") and "scratches" not in d["text"] and "touches" not in d["text"])
    d["text"] = d["text"].replace("C ", "C slowly ", 1)
    ann_path.write_text(json.dumps(ann))
    again = build(out, egoexo4d=raw_copy / "ee", cfg=CFG)
    assert counts(again) == (1, n - 1)  # just the edited clip
    texts = {r["action_description"] for r in records(out).values()}
    failed = [json.loads(x)["key"] for x in (out / "failures.jsonl").read_text().splitlines()]
    assert any("slowly" in t for t in texts) or failed  # the new text (or its clip's drop), never the old one
    assert not any(t == d["text"].replace("C slowly ", "C ", 1) for t in texts)
    other = build(out, egoexo4d=raw_copy / "ee", cfg=BuildConfig(shard_maxcount=4, plots=False, readers=BUILD_READERS,
                                                                 overrides={**BUILD_OVERRIDES, "n_points": 256}))
    assert counts(other) == (n, 0)  # other parameters: every clip again
    assert all(r["points"].shape == (256, 6) for r in records(out).values())
    hashes = {r["params_hash"] for r in records(out).values()}
    assert len(hashes) == 1


def test_samples_of_removed_tasks_are_not_kept(raw_copy, tmp_path):
    out = tmp_path / "ds"
    build(out, egoexo4d=raw_copy / "ee", cfg=CFG)
    before = set(records(out)) | {json.loads(x)["key"] for x in (out / "failures.jsonl").read_text().splitlines()}
    ann_path = next((raw_copy / "ee" / "annotations").glob("*.json"))
    ann = json.loads(ann_path.read_text())
    for take_anns in ann["annotations"].values():
        for a in take_anns:
            a["descriptions"] = a["descriptions"][:1]  # the first action only (the others come later in the take)
    ann_path.write_text(json.dumps(ann))
    summary = build(out, egoexo4d=raw_copy / "ee", cfg=CFG)
    after = set(records(out)) | {json.loads(x)["key"] for x in (out / "failures.jsonl").read_text().splitlines()}
    assert after < before and summary["pruned"] == len(before - after)
    assert len(list((out / ".work" / "clips").glob("*/*.json"))) == len(after)


def test_another_dataset_in_out_is_refused_unless_overwrite(raw_copy, tmp_path, capsys):
    out = tmp_path / "ds"
    build(out, egoexo4d=raw_copy / "ee", cfg=CFG)
    with pytest.raises(BuildError, match=r"holds a dataset built from .*egoexo4d.*--overwrite"):
        build(out, hot3d=raw_copy / "h", cfg=CFG)  # another source: would have merged the old train split
    moved = tmp_path / "moved"
    (raw_copy / "ee").rename(moved)
    args = ["build", "egoexo4d", "--root", str(moved), "--out", str(out)]
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err  # another raw root
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "README.md").write_text("my notes")
    with pytest.raises(BuildError, match="files that are not an egotraj build's"):
        build(tmp_path / "foreign", egoexo4d=moved, cfg=CFG)
    summary = build(out, hot3d=raw_copy / "h", cfg=CFG, overwrite=True)
    assert set(summary["splits"]) <= {"test"} and not list((out / "data").glob("train-*"))
