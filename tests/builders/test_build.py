"""Building the dataset from synthetic raw sets: readers, resumability, shards, loading, safety, publishing."""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import tarfile
import threading
import time
from dataclasses import replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("open3d", reason="install egotraj[build]")

from egotraj_builders.build import BuildConfig, build
from egotraj_builders.readers.egoexo4d import EgoExo4DReader
from egotraj_builders.readers.hot3d import Hot3DClipsReader, read_pose_csv
from egotraj_builders.stages.poses import trajectory_from_poses
from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d
from egotraj_builders.synthetic.hot3d_layout import write_hot3d
from egotraj_builders.synthetic.world import TakeConfig

import egotraj_data
from egotraj_data.records import from_sample
from egotraj_data.shards import ShardError, iter_samples

SMALL = TakeConfig(width=128, height=128, actions=2, spacing_s=4.5)
CFG = BuildConfig(shard_maxcount=2)


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    root = tmp_path_factory.mktemp("raw")
    write_egoexo4d(root / "ee", 3, seed=3, config=SMALL, progress=False)
    write_hot3d(root / "h", 1, seed=3, config=replace(SMALL, actions=1), progress=False)
    return root


@pytest.fixture(scope="module")
def dataset(raw, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "egotraj"
    summary = build(out, egoexo4d=raw / "ee", hot3d=raw / "h", cfg=CFG)
    return out, summary


def shard_bytes(root: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((root / "data").glob("*.tar"))}


def all_records(root: Path) -> list[dict]:
    return [from_sample(s) for p in sorted((root / "data").glob("*.tar")) for s in iter_samples(p)]


def test_egoexo4d_reader_filters_as_the_paper(raw, tmp_path):
    ee = tmp_path / "ee"
    shutil.copytree(raw / "ee", ee)
    takes = json.loads((ee / "takes.json").read_text())
    takes[0]["parent_task_name"] = "Soccer"  # a scenario the paper drops
    (ee / "takes.json").write_text(json.dumps(takes))
    splits = EgoExo4DReader(ee)._split_generators()
    tasks = [t for ts in splits.values() for t in ts]
    assert tasks and all(t.take_uid != takes[0]["take_uid"] for t in tasks)
    assert not any("quickly" in t.text for t in tasks)  # the rejected annotation's copies
    assert not any(t.text.startswith("The man") for t in tasks)  # subject "O"
    assert {t.meta["ego_cam"] for t in tasks} == {"aria01", "aria02"}
    assert all(t.end_s - t.start_s == pytest.approx(4.0) for t in tasks if t.start_s > 0)
    train = {t.take_uid for t in splits.get("train", [])}
    val = {t.take_uid for t in splits.get("validation", [])}
    assert not train & val


def test_egoexo4d_clip_matches_the_generator_truth(raw):
    reader = EgoExo4DReader(raw / "ee")
    task = next(t for ts in reader._split_generators().values() for t in ts)
    clip = reader.load_clip(task)
    gt = json.loads((Path(task.sidecar) / "gt.json").read_text())
    assert clip.rgb.shape[1:] == (128, 128, 3) and len(clip.rgb) == 81  # 4 s at 20 fps, inclusive
    np.testing.assert_allclose(clip.K[0, 0], gt["intrinsics"]["fx"])
    assert np.all(np.diff(clip.frames) >= 1) and clip.extras["gt_depth"].shape == (81, 128, 128)
    act = min(gt["actions"], key=lambda a: abs(a["timestamp"] - task.timestamp))
    assert task.text == act["text"]


def test_build_outputs_and_records_against_truth(dataset, raw):
    out, summary = dataset
    assert {"README.md", "stats.json", "manifest.json", "failures.jsonl"} <= {p.name for p in out.iterdir()}
    recs = all_records(out)
    assert {r["split"] for r in recs} >= {"train", "test"}
    n_fail = len((out / "failures.jsonl").read_text().splitlines())
    assert n_fail == summary["failures"]
    for r in recs:
        egotraj_data.validate(r)
        assert "." not in r["key"]
        b = json.loads(r["backends"])
        if r["source"] == "hot3d":
            assert b["trajectory"] == "hot3d_ground_truth"
        else:
            assert b["depth"] == "oracle" and b["segment"] == "oracle"
    # HOT3D trajectories are the ground-truth poses in first-frame camera coordinates, rotation relative to t=0
    h = next(r for r in recs if r["source"] == "hot3d")
    sc = raw / "h" / "ground_truth" / "clip-000001"
    gt = json.loads((sc / "gt.json").read_text())
    with np.load(sc / "poses.npz") as z:
        cam, objs = z["camera"][h["frame_indices"]], z["objects"][h["frame_indices"]]
    body = next(i for i, r in enumerate(gt["instances"]) if r["name"] == gt["actions"][0]["body"])
    ref = trajectory_from_poses(cam, objs[:, body], h["positions"][0].astype(float))
    np.testing.assert_allclose(h["positions"], ref["positions"], atol=1e-4)
    np.testing.assert_allclose(h["rotvecs"], ref["rotvecs"], atol=1e-4)
    np.testing.assert_allclose(h["camera_poses"], ref["camera_poses"], atol=1e-4)
    assert h["action_description"] == gt["actions"][0]["text"]
    # Ego-Exo4D trajectories extracted by the pipeline are close to the truth (128² video: a loose bound)
    errs = []
    for r in recs:
        if r["source"] != "egoexo4d":
            continue
        take = r["key"].split("_")[1]
        sc = next(p for p in (raw / "ee" / "ground_truth").iterdir() if p.name.replace("_", "-") == take)
        g = json.loads((sc / "gt.json").read_text())
        with np.load(sc / "poses.npz") as z:
            cam, objs = z["camera"][r["frame_indices"]], z["objects"][r["frame_indices"]]
        act = min(g["actions"], key=lambda a: abs(a["start_s"] - r["start_s"]))
        assert act["text"] == r["action_description"]
        body = next(i for i, x in enumerate(g["instances"]) if x["name"] == act["body"])
        ref = trajectory_from_poses(cam, objs[:, body], r["positions"][0].astype(float))
        errs.append(np.linalg.norm(r["positions"] - ref["positions"], axis=1).mean())
        np.testing.assert_allclose(r["camera_poses"], ref["camera_poses"], atol=0.03)
    assert errs and np.median(errs) < 0.02, errs


def test_card_and_stats(dataset):
    out, summary = dataset
    from datasets.utils.metadata import MetadataConfigs
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(out / "README.md")
    configs = MetadataConfigs.from_dataset_card_data(card.data)
    assert configs["default"]["data_files"][0]["path"].startswith("data/")
    splits = {s["name"]: s for s in card.data.dataset_info["splits"]}
    for name, s in summary["splits"].items():
        assert splits[name]["num_examples"] == s["num_examples"]
    stats = json.loads((out / "stats.json").read_text())
    assert len(stats["splits"]["train"]["pose6d_rpy"]["q01"]) == 6
    man = json.loads((out / "manifest.json").read_text())
    assert set(man["files"]) == {f"data/{p.name}" for p in (out / "data").glob("*.tar")}


def test_load_dataset_offline_roundtrip(dataset):
    import datasets

    out, _ = dataset
    ds = datasets.load_dataset(str(out), split="train")
    assert ds.features["positions.npy"].shape == (None, 3)
    raw_recs = {r["key"]: r for r in all_records(out)}
    loaded = egotraj_data.load(out, split="train")
    streamed = list(egotraj_data.load(out, split="train", streaming=True))
    piped = list(egotraj_data.webdataset_pipeline(out, split="train"))
    assert len(loaded) == len(streamed) == len(piped) == len(ds)
    for rec in [loaded[i] for i in range(len(loaded))] + streamed + piped:
        ref = raw_recs[rec["key"]]
        assert set(rec) == set(ref)
        for k, v in ref.items():
            if isinstance(v, np.ndarray):
                np.testing.assert_array_equal(rec[k], v, err_msg=k)
            elif isinstance(v, float):
                assert rec[k] == pytest.approx(v, rel=1e-6), k
            else:
                assert rec[k] == v, k


def test_trajectory_only_fields(dataset):
    out, _ = dataset
    fields = ["positions", "rotvecs"]
    for rec in list(egotraj_data.webdataset_pipeline(out, split="train", fields=fields)) + [
            egotraj_data.load(out, split="train", fields=fields)[0]]:
        assert "image" not in rec and "points" not in rec and rec["positions"].shape[1] == 3
        assert rec["verb"]  # the scalars of meta.json come along
    with pytest.raises(KeyError, match="unknown field"):
        egotraj_data.load(out, split="train", fields=["positons"])


def _tar_with(members: dict[str, bytes], path: Path) -> Path:
    with tarfile.open(path, "w") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


class _Evil:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ.get('EGOTRAJ_PWNED', '/tmp/egotraj_pwned')}",))


def test_pickle_members_are_never_executed(dataset, tmp_path, monkeypatch):
    out, _ = dataset
    flag = tmp_path / "pwned"
    monkeypatch.setenv("EGOTRAJ_PWNED", str(flag))
    ds = tmp_path / "ds"
    shutil.copytree(out, ds, ignore=shutil.ignore_patterns(".work"))
    shard = sorted((ds / "data").glob("train-*.tar"))[0]
    samples = list(iter_samples(shard))
    members = {}
    for s in samples:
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


def test_corrupt_shard_error_names_the_shard(dataset, tmp_path):
    out, _ = dataset
    ds = tmp_path / "ds"
    shutil.copytree(out, ds, ignore=shutil.ignore_patterns(".work"))
    shard = sorted((ds / "data").glob("train-*.tar"))[0]
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 3])
    with pytest.raises(ShardError, match=f"{shard.name}: sha256 does not match"):
        egotraj_data.load(ds, split="train")
    with pytest.raises(ShardError, match=f"{shard.name}: corrupt"):
        list(egotraj_data.webdataset_pipeline(ds, split="train", verify_checksums=False))


def test_kill_9_then_resume_gives_identical_shards(raw, dataset, tmp_path):
    out, _ = dataset
    target = tmp_path / "resumed"
    code = ("import sys; from egotraj_builders.build import build, BuildConfig;"
            f"build({str(target)!r}, egoexo4d={str(raw / 'ee')!r}, hot3d={str(raw / 'h')!r}, cfg=BuildConfig(shard_maxcount=2))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    work = target / ".work" / "clips"
    deadline = time.time() + 120
    while time.time() < deadline and not list(work.glob("*/*.tar")) + list(work.glob("*/*.fail.json")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_done = len(list(work.glob("*/*.tar")) + list(work.glob("*/*.fail.json")))
    assert n_done >= 1
    summary = build(target, egoexo4d=raw / "ee", hot3d=raw / "h", cfg=CFG)
    assert sum(v.get("skipped", 0) for k, v in summary.items() if k in ("egoexo4d", "hot3d")) >= 1
    assert shard_bytes(target) == shard_bytes(out)
    keys = [r["key"] for r in all_records(target)]
    assert len(keys) == len(set(keys))


def test_parallel_build_equals_serial(raw, dataset, tmp_path):
    out, _ = dataset
    build(tmp_path / "par", egoexo4d=raw / "ee", hot3d=raw / "h", cfg=CFG, workers=2)
    assert shard_bytes(tmp_path / "par") == shard_bytes(out)


def test_ray_executor_equals_local(raw, dataset, tmp_path):
    pytest.importorskip("ray", reason="install egotraj[ray]")
    out, _ = dataset
    build(tmp_path / "ray", egoexo4d=raw / "ee", hot3d=raw / "h", cfg=CFG, workers=2, executor="ray")
    assert shard_bytes(tmp_path / "ray") == shard_bytes(out)


def test_hot3d_pose_csv_is_w_first(tmp_path):
    p = tmp_path / "dynamic_objects.csv"
    p.write_text("object_uid,timestamp[ns],t_wo_x[m],t_wo_y[m],t_wo_z[m],q_wo_w,q_wo_x,q_wo_y,q_wo_z\n"
                 "7,200,1,2,3,0.7071068,0.7071068,0,0\n7,100,0,0,0,1,0,0,0\n8,100,,,,,,,\n")
    poses = read_pose_csv(p)
    ts, T = poses["7"]
    assert ts.tolist() == [100, 200] and "8" not in poses
    np.testing.assert_allclose(T[1][:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-6)  # 90 deg about x
    np.testing.assert_allclose(T[1][:3, 3], [1, 2, 3])


def test_hot3d_windows_pick_the_most_displaced_object(raw):
    tasks = Hot3DClipsReader(raw / "h")._split_generators()["test"]
    gt = json.loads((raw / "h" / "ground_truth" / "clip-000001" / "gt.json").read_text())
    assert len(tasks) == 1
    bop_of = gt["bop_ids"]
    assert tasks[0].meta["bop_id"] == str(bop_of[gt["actions"][0]["body"]])


class _MockHub:
    def __init__(self):
        self.calls = []
        hub = self

        class H(BaseHTTPRequestHandler):
            def _send(self, code, obj):
                b = json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(b)))
                self.end_headers()
                self.wfile.write(b)

            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
                hub.calls.append((self.path, body))
                base = f"http://127.0.0.1:{self.server.server_address[1]}"
                if self.path == "/api/repos/create":
                    return self._send(200, {"url": f"{base}/datasets/me/egotraj"})
                if self.path == "/api/validate-yaml":
                    return self._send(200, {"errors": [], "warnings": []})
                if "/preupload/" in self.path:
                    files = json.loads(body)["files"]
                    return self._send(200, {"files": [{"path": f["path"], "uploadMode": "regular",
                                                       "shouldIgnore": False} for f in files]})
                if "/commit/" in self.path:
                    return self._send(200, {"commitUrl": f"{base}/datasets/me/egotraj/commit/{'a' * 40}",
                                            "commitOid": "a" * 40})
                return self._send(404, {"error": self.path})

            def do_GET(self):
                hub.calls.append((self.path, b""))
                self._send(404, {"error": self.path})

            def log_message(self, *a):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()


def test_publish_against_a_loopback_hub(dataset, monkeypatch):
    out, _ = dataset
    monkeypatch.setenv("HF_HUB_DISABLE_XET", "1")
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    import huggingface_hub.constants as c

    monkeypatch.setattr(c, "HF_HUB_OFFLINE", False)
    hub = _MockHub()
    from egotraj_builders.publish import publish

    url = publish(out, "me/egotraj", endpoint=hub.url, token="hf_dummy")
    hub.server.shutdown()
    assert url.endswith("/datasets/me/egotraj")
    paths = [p for p, _ in hub.calls]
    assert "/api/repos/create" in paths and any("/commit/main" in p for p in paths)
    commit = next(b for p, b in hub.calls if "/commit/main" in p).decode()
    ops = [json.loads(line) for line in commit.splitlines() if line.strip()]
    uploaded = {o["value"]["path"] for o in ops if o.get("key") == "file"}
    assert {"README.md", "manifest.json", "stats.json"} <= uploaded
    assert {f"data/{p.name}" for p in (out / "data").glob("*.tar")} <= uploaded
    assert not any(".work" in u or "failures" in u for u in uploaded)


def test_train_and_eval_cli_on_the_built_dataset(dataset, tmp_path, capsys):
    pytest.importorskip("torch", reason="install egotraj[models]")
    from egotraj_data.cli import main

    out, _ = dataset
    run = tmp_path / "run"
    assert main(["train", "--config", "recipes/seq2seq.yaml", "--data", str(out), "--output-dir", str(run),
                 "--epochs", "2"]) == 0
    assert main(["eval", "--model", str(run), "--data", str(out), "--split", "test", "--samples", "3",
                 "--json", str(tmp_path / "eval.json")]) == 0
    res = json.loads((tmp_path / "eval.json").read_text())
    assert set(res["table3"]) == {"run", "still", "mean_training_trajectory"}
    for row in res["table3"].values():
        assert {"ade", "fde", "ade_2d", "fde_2d", "gd", "n_malformed"} <= set(row)
    assert "best_of_3_ade" in res["table5"]["run"]
    assert "Tab. 3" in capsys.readouterr().out


def test_caption_train_and_eval_cli_on_the_built_dataset(dataset, tmp_path, capsys):
    """`egotraj train --config caption-blip2` (a tiny local BLIP-2) and `egotraj eval-caption` -> Tab. 7."""
    pytest.importorskip("torch", reason="install egotraj[models]")
    pytest.importorskip("nltk", reason="install egotraj[caption]")
    from egotraj_models.caption_metrics import GloVe, MetricUnavailable, wordnet
    from egotraj_models.tiny import tiny_text_tokenizer, tiny_vlm

    from egotraj_data.cli import main

    try:
        wordnet(), GloVe()
    except MetricUnavailable as e:
        if os.environ.get("EGOTRAJ_REQUIRE_CAPTION_METRICS") == "1":
            raise
        pytest.skip(str(e))
    out, _ = dataset
    tok = tiny_text_tokenizer()
    model, improc = tiny_vlm("blip2", tok)
    src = tmp_path / "tiny-blip2"
    for obj in (model, tok, improc):
        obj.save_pretrained(src)
    run = tmp_path / "cap"
    assert main(["train", "--config", "caption-blip2", "--model", str(src), "--data", str(out), "--output-dir",
                 str(run), "--epochs", "1"]) == 0
    js, preds = tmp_path / "tab7.json", tmp_path / "preds.jsonl"
    assert main(["eval-caption", "--model", str(run), "--data", str(out), "--split", "test", "--impl", "nltk",
                 "--json", str(js), "--predictions", str(preds)]) == 0
    printed = capsys.readouterr().out
    assert "Tab. 7" in printed and "Sim_v" in printed and "nltk" in printed
    res = json.loads(js.read_text())
    assert res["rows"][0]["trajectory"] is True and res["rows"][0]["n"] == res["n"] > 0
    assert {"sim_v", "meteor", "bleu4", "implementation"} <= set(res["rows"][0])
    lines = [json.loads(x) for x in preds.read_text().splitlines()]
    assert len(lines) == res["n"] and {"key", "reference", "generated"} <= set(lines[0])
    assert main(["eval-caption", "--model", str(run), "--data", str(out), "--without", "--impl", "nltk",
                 "--json", str(js)]) == 0
    assert json.loads(js.read_text())["rows"][0]["trajectory"] is False
    assert main(["eval-caption", "--model", str(tmp_path / "nope"), "--data", str(out)]) == 2
