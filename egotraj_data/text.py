"""Text conventions of action descriptions (Ego-Exo4D style: "C picks up the mug ...")."""

from __future__ import annotations

import gzip
import re
from collections.abc import Callable
from functools import lru_cache
from importlib.resources import files

_SUBJECT_PREFIX = re.compile(r"^\s*(?:#\s*)?C\s+(?:C\s+)?", flags=re.IGNORECASE)


def normalize_description(text: str) -> str:
    """Strip the camera-wearer marker and normalise whitespace and the final period.

    Ego-Exo4D atomic descriptions begin with ``"C "`` for the camera wearer (older Ego4D
    narrations with ``"#C C "``). The normalised form starts with the verb.

    Example:
        >>> normalize_description("C picks up the mug from the table.")
        'picks up the mug from the table'
    """
    if not isinstance(text, str):
        raise TypeError(f"description must be a str, got {type(text).__name__}")
    out = _SUBJECT_PREFIX.sub("", text, count=1)
    out = re.sub(r"\s+", " ", out).strip()
    return out.rstrip(".").strip()


# Phrasal particles that belong to the verb ("picks up", "puts down", "turns over", "hands over").
_PARTICLES = ("up", "down", "over", "off", "out", "away", "back", "on", "around", "aside", "in")
_PHRASAL = {("pick", "up"), ("put", "down"), ("set", "down"), ("turn", "over"), ("hand", "over"), ("take", "out"),
            ("take", "off"), ("put", "on"), ("put", "away"), ("put", "back"), ("turn", "around"), ("turn", "on"),
            ("turn", "off"), ("pick", "out"), ("put", "in"), ("take", "in"), ("set", "aside"), ("put", "aside"),
            ("lift", "up"), ("pull", "out"), ("pull", "up"), ("pull", "off"), ("throw", "away"), ("wipe", "down"),
            ("screw", "on"), ("screw", "off"), ("tear", "off"), ("cut", "off"), ("move", "away"), ("push", "away"),
            ("push", "back"), ("pour", "out"), ("hold", "up"), ("shake", "off"), ("give", "back"), ("bring", "back")}
_RULES = (("s", ""), ("ies", "y"), ("es", "e"), ("es", ""), ("ed", "e"), ("ed", ""), ("ing", "e"), ("ing", ""))


@lru_cache(maxsize=1)
def _wordnet_verbs() -> tuple[frozenset[str], dict[str, tuple[str, ...]]]:
    """WordNet 3.0's single-word verb lemmas and verb exception list (shipped with the package)."""
    lemmas, exceptions = set(), {}
    with gzip.open(files("egotraj_data").joinpath("data/wordnet_verbs.txt.gz").open("rb"), "rt") as f:
        for line in f:
            kind, _, rest = line.rstrip("\n").partition(" ")
            if kind == "L":
                lemmas.add(rest)
            elif kind == "E":
                form, *lemma = rest.split()
                exceptions[form] = tuple(lemma)
    return frozenset(lemmas), exceptions


def is_verb(word: str) -> bool:
    """Whether ``word`` (a lemma) is a verb in WordNet 3.0."""
    return word.lower() in _wordnet_verbs()[0]


def verb_lemma(word: str) -> str:
    """Verb lemma of an inflected form.

    Verb lemma of an inflected form, as WordNet's ``morphy`` finds it ("places" -> "place", "focuses" ->
    "focus", "unties" -> "untie", "has" -> "have"); the dataset's ``verb`` and the caption metrics both use it.

    The exception list first, then the detachment rules (``-s``, ``-ies``, ``-es``, ``-ed``, ``-ing``), keeping
    the first candidate that is a WordNet verb; a word WordNet does not know loses a plain ``-s``.

    Example:
        >>> [verb_lemma(w) for w in ("picks", "focuses", "unties", "carries", "sets")]
        ['pick', 'focus', 'untie', 'carry', 'set']
    """
    w = word.lower()
    lemmas, exceptions = _wordnet_verbs()
    candidates = [w, *exceptions.get(w, ())] if w in exceptions else [w] + [
        w[: -len(old)] + new for old, new in _RULES if w.endswith(old) and len(w) > len(old)]
    for c in candidates:
        if c in lemmas:
            return c
    return w[:-1] if w.endswith("s") and not w.endswith("ss") and len(w) > 2 else w


def extract_verb(text: str, lemmatize: Callable[[str], str] = verb_lemma) -> str:
    """Main verb lemma of an Ego-Exo4D description, phrasal particle kept.

    The verb is the first word after the subject marker; a following particle joins it when the pair
    is a known phrasal verb, or when the particle follows the object ("picks the cup up").
    ``lemmatize`` maps the verb's surface form to its lemma (:func:`verb_lemma`, WordNet's, by default).

    Example:
        >>> extract_verb("C picks up the mug from the table.")
        'pick up'
        >>> extract_verb("C puts the knife down.")
        'put down'
    """
    words = re.findall(r"[a-zA-Z']+", normalize_description(text))
    if not words:
        return ""
    verb = lemmatize(words[0].lower())
    rest = [w.lower() for w in words[1:]]
    if rest and (verb, rest[0]) in _PHRASAL:
        return f"{verb} {rest[0]}"
    # separated particle: "picks the cup up", "sets the bowl down" (particle within the next 4 words, at the end)
    for i, w in enumerate(rest[:5]):
        if w in _PARTICLES and (verb, w) in _PHRASAL and (i == len(rest) - 1 or rest[i + 1] in ("on", "from", "with")):
            return f"{verb} {w}"
    return verb
