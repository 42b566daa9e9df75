"""Stage 1a, the manipulated object and whether it is rigid (paper §3.1: non-rigid objects are left out).

``lexicon`` names the object by rule (the first noun phrase after the verb) and calls it non-rigid when it
is in a lexicon of deformable things; ``llm`` asks an OpenAI-compatible model with the paper's few-shot
prompt. A name the clip already carries (HOT3D's object library, ``meta.json`` ``object``) is kept.
"""

from __future__ import annotations

import re

NON_RIGID = frozenset("""towel cloth rag napkin tissue paper dough bag plastic-bag rope string thread
shirt sock jacket glove tape wire cable sponge bread batter lettuce noodle noodles spinach dough
blanket sheet bandage gauze strap band chain hose""".split())
_ARTICLES = r"(?:the|a|an|his|her|their|some|another)"
_STOP = r"(?:\s+(?:from|on|onto|into|in|to|with|towards|toward|at|off|over|under|away|closer|around|up|down|"
_STOP += r"forward|back|aside|out|of|and|using|by|for|vigorously|half)\b|[.,;]|$)"


def extract_object_name(text: str) -> str | None:
    """The manipulated object in an Ego-Exo4D-style description: the first noun phrase after the verb.

    Example:
        >>> extract_object_name("C picks up the mug from the table.")
        'mug'
        >>> extract_object_name("C opens the lid of the pot.")
        'lid'
    """
    m = re.search(rf"\b{_ARTICLES}\s+([a-z][a-z\- ]*?){_STOP}", text.lower())
    return m.group(1).strip() if m else None


class LexiconRigidity:
    """Object name by rule, rigidity by a lexicon of deformable things (towel, cloth, dough, ...)."""

    def __init__(self, *, extra_non_rigid: list[str] | None = None):
        """``extra_non_rigid``: more names (or head nouns) to treat as deformable."""
        self.non_rigid = NON_RIGID | set(extra_non_rigid or [])

    def classify(self, text: str, object_name: str | None = None) -> tuple[str | None, bool | None]:
        """``(name, rigid)``; ``(None, None)`` when no object can be named."""
        name = object_name or extract_object_name(text or "")
        if name is None:
            return None, None
        head = name.split()[-1]
        return name, not (head in self.non_rigid or name in self.non_rigid)


class LLMObjectRigidity:
    """Object name and rigidity from an OpenAI-compatible chat model (few-shot, text only).

    Args:
        model, base_url, cache_dir: the endpoint (defaults from the environment, see ``llm.ChatClient``).
    """

    def __init__(self, *, model: str | None = None, base_url: str | None = None, cache_dir: str | None = None):
        """Connect lazily; the endpoint must be configured (checked here)."""
        from egotraj_builders.llm import ChatClient

        self.client = ChatClient.from_env(model=model, base_url=base_url, cache_dir=cache_dir)

    def classify(self, text: str, object_name: str | None = None) -> tuple[str | None, bool | None]:
        """Ask the model (the given name, if any, is passed along as a hint)."""
        from egotraj_builders.llm import object_rigidity

        return object_rigidity(self.client, text, object_name)
