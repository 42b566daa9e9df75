"""Description text conventions: the subject marker, the verb and its lemma (core, no WordNet install)."""

from __future__ import annotations

import pytest

from egotraj_data.text import extract_verb, is_verb, normalize_description, verb_lemma


@pytest.mark.parametrize("text,verb", [
    ("C picks up the mug from the table.", "pick up"), ("C puts the knife down.", "put down"),
    ("C focuses the camera.", "focus"), ("C unties the shoelace.", "untie"), ("C carries the box", "carry"),
    ("#C C washes the plate", "wash"), ("C has the cup.", "have"), ("C does the dishes.", "do"),
    ("C turns over the pancake.", "turn over"), ("C sets the bowl down", "set down"), ("", ""),
])
def test_extract_verb(text, verb):
    assert extract_verb(text) == verb


def test_lemmas_and_unknown_words():
    assert [verb_lemma(w) for w in ("closes", "places", "stirred", "lifting", "took")] == [
        "close", "place", "stir", "lift", "take"]
    assert verb_lemma("frobnicates") == "frobnicate" and verb_lemma("glass") == "glass"
    assert is_verb("pick") and not is_verb("the") and not is_verb("red")


def test_normalize_description():
    assert normalize_description("C  picks up the mug.") == "picks up the mug"
    with pytest.raises(TypeError, match="must be a str"):
        normalize_description(None)
