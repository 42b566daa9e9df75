"""Text conventions of action descriptions (Ego-Exo4D style: "C picks up the mug ...")."""

from __future__ import annotations

import re
from collections.abc import Callable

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
_IRREGULAR = {"puts": "put", "sets": "set", "cuts": "cut", "holds": "hold", "takes": "take", "gives": "give",
              "brings": "bring", "throws": "throw", "shakes": "shake", "places": "place", "moves": "move",
              "removes": "remove", "rotates": "rotate", "closes": "close", "uses": "use", "raises": "raise",
              "tilts": "tilt", "slides": "slide", "wipes": "wipe", "squeezes": "squeeze", "does": "do",
              "goes": "go", "has": "have", "is": "be", "washes": "wash", "pushes": "push", "touches": "touch",
              "stirs": "stir", "pours": "pour", "opens": "open", "drags": "drag", "flips": "flip", "grabs": "grab",
              "picks": "pick", "lifts": "lift", "shifts": "shift", "turns": "turn", "folds": "fold",
              "hands": "hand", "pulls": "pull", "dips": "dip", "mixes": "mix", "fixes": "fix", "catches": "catch",
              "reaches": "reach", "dries": "dry", "tries": "try", "carries": "carry", "applies": "apply"}


def lemma_3sg(word: str) -> str:
    """Lemma of a third-person-singular verb by rule ("places" -> "place", "carries" -> "carry")."""
    w = word.lower()
    if w in _IRREGULAR:
        return _IRREGULAR[w]
    if w.endswith("ies") and len(w) > 4:
        return w[:-3] + "y"
    if w.endswith(("sses", "shes", "ches", "xes", "zzes")):
        return w[:-2]
    if w.endswith("s") and not w.endswith("ss") and len(w) > 2:
        return w[:-1]
    return w


def extract_verb(text: str, lemmatize: Callable[[str], str] = lemma_3sg) -> str:
    """Main verb lemma of an Ego-Exo4D description, phrasal particle kept.

    The verb is the first word after the subject marker; a following particle joins it when the pair
    is a known phrasal verb, or when the particle follows the object ("picks the cup up").
    ``lemmatize`` maps the verb's surface form to its lemma: the rule table here by default, WordNet's
    ``morphy`` in ``egotraj_models.caption_metrics`` (which the caption metrics use).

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
