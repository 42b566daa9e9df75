"""``egotraj train`` and ``egotraj eval`` / ``eval-caption`` on a dataset directory (the core fixture)."""

from __future__ import annotations

import json
import os

import pytest


def test_train_and_eval_cli_on_a_dataset(tiny_dataset, tmp_path, capsys):
    pytest.importorskip("torch", reason="install egotraj[models]")
    from egotraj_data.cli import main

    out, _ = tiny_dataset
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


def test_caption_train_and_eval_cli_on_a_dataset(tiny_dataset, tmp_path, capsys):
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
    out, _ = tiny_dataset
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
