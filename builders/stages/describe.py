"""Stage 0, the action description: the annotation that came with the clip, the synthetic truth, or an LLM.

Ego-Exo4D clips carry their atomic description (``given``). HOT3D has none: the paper has GPT-4o write
one from the frames together with its start and end (``llm``); the ``description`` localiser then uses
that span. Backends return :class:`Description`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Description:
    """An action description and, when the describer also located it, its span (seconds, clip clock)."""

    text: str
    span: tuple[float, float] | None = None


class GivenDescription:
    """The description the clip carries (``meta.json`` ``action``, the Ego-Exo4D annotation)."""

    def __init__(self):
        """No parameters."""

    def describe(self, clip) -> Description:
        """The clip's own description; "" when it has none (the rigidity stage then names no object)."""
        return Description(clip.action or "")


class OracleDescription:
    """The synthetic world's description and true span (``clip.truth``)."""

    def __init__(self):
        """No parameters."""

    def describe(self, clip) -> Description:
        """Truth text and span; ``ValueError`` without the synthetic ground truth."""
        if clip.truth is None or clip.truth.text is None:
            raise ValueError("describe 'oracle' needs the synthetic ground truth (a ground_truth/ sidecar)")
        return Description(clip.truth.text, clip.truth.span)


class LLMDescription:
    """A description of what the wearer does with ``clip.object_name``, with its span, from indexed frames.

    Args:
        model, base_url, cache_dir: the OpenAI-compatible endpoint (defaults from the environment, see
            :class:`egotraj_builders.llm.ChatClient`).
        max_frames: frames shown to the model (the paper: 8).
    """

    def __init__(self, *, model: str | None = None, base_url: str | None = None, cache_dir: str | None = None,
                 max_frames: int = 8):
        """Connect lazily; the endpoint must be configured (checked here)."""
        from egotraj_builders.llm import ChatClient

        self.client = ChatClient.from_env(model=model, base_url=base_url, cache_dir=cache_dir)
        self.max_frames = int(max_frames)

    def describe(self, clip) -> Description:
        """Ask the model; its start and end frames become the span."""
        from egotraj_builders.llm import describe_hot3d

        if not clip.object_name:
            raise ValueError("describe 'llm' needs the object's name (HOT3D gives it)")
        text, start, end = describe_hot3d(self.client, clip.rgb, clip.times, clip.object_name, self.max_frames)
        return Description(text, (start, end))
