"""Direction words decide the prediction: paired descriptions that differ only in "left" / "right" / ...

A Seq2Seq trained on grounded synthetic "move" takes must move the object the way each phrase says; USST,
which does not read the description, is the control that shows the check can fail.
"""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="install egotraj[models]")
pytest.importorskip("open3d", reason="the synthetic records need egotraj[build]")

from egotraj_models.evaluate import DIRECTION_PAIRS, direction_agreement  # noqa: E402
from egotraj_models.seq2seq_train import Seq2SeqRunner  # noqa: E402
from egotraj_models.synthetic_records import synthetic_records  # noqa: E402
from egotraj_models.train import Recipe, train  # noqa: E402


@pytest.fixture(scope="module")
def moves():
    return (synthetic_records(160, seed=3, size=32, verbs=("move",)),
            synthetic_records(12, seed=4, size=32, verbs=("move",), split="test"))


def _trained(family, recs, tmp_path, epochs=20):
    recipe = Recipe(model=family, data="unused", output_dir=str(tmp_path / family), epochs=epochs, batch_size=8,
                    warmup_epochs=1, lr_other=1e-3, extra={"config": {"hidden": 64, "layers": 2}})
    return Seq2SeqRunner.load(train(recipe, train_records=recs, val_records=recs[-16:]))


def _agreement(runner, test):
    return direction_agreement(lambda recs: [p[0] for p in runner.predict(recs)], test)


def test_grounded_move_takes_say_where_the_object_goes(moves):
    train_recs, _ = moves
    assert all(r["motion"] == "move" for r in train_recs)
    phrases = {p for p in DIRECTION_PAIRS for r in train_recs if p in r["action_description"]}
    assert phrases == set(DIRECTION_PAIRS)  # every phrase occurs in training


def test_direction_words_move_the_prediction_the_stated_way(moves, tmp_path):
    train_recs, test = moves
    got = _agreement(_trained("seq2seq", train_recs, tmp_path), test)
    assert got["all"] >= 0.9, got  # (this configuration, recipe seeds 0-2: 0.96-0.98)
    assert min(got[p] for p in DIRECTION_PAIRS) >= 0.75, got  # text-blind: <= 0.5 on one phrase of each pair


def test_a_text_blind_model_cannot_follow_them(moves, tmp_path):
    train_recs, test = moves
    got = _agreement(_trained("usst", train_recs, tmp_path, epochs=2), test)  # text-blind however long it trains
    assert got["all"] <= 0.75, got  # the four phrases get one prediction: at best two of four agree
