"""Typed errors raised by EgoTraj: one hierarchy so callers can catch everything the package raises."""

from __future__ import annotations


class EgoTrajError(Exception):
    """Base class of every error EgoTraj raises on purpose."""


class SchemaError(EgoTrajError, ValueError):
    """A record does not match the sample schema.

    ``problems`` lists every offending ``(field, message)`` pair, gathered before raising.
    """

    def __init__(self, problems: list[tuple[str, str]], *, where: str | None = None):
        self.problems = list(problems)
        self.where = where
        head = f"{where}: " if where else ""
        lines = "; ".join(f"field '{f}': {m}" for f, m in self.problems)
        super().__init__(f"{head}{len(self.problems)} schema problem(s): {lines}")

    def __reduce__(self):
        """Pickle by the constructor's arguments: an error raised in a worker process reaches the caller whole."""
        return _schema_error, (self.problems, self.where), self.__dict__


def _schema_error(problems, where):
    """:class:`SchemaError` from its pickled arguments (``where`` is keyword-only)."""
    return SchemaError(problems, where=where)


class ConventionError(EgoTrajError, ValueError):
    """An array does not follow the declared convention (shape, frame, quaternion order)."""


class BackendNotFoundError(EgoTrajError, KeyError):
    """A backend name is not in its stage's registry."""

    def __str__(self) -> str:  # KeyError quotes its message; we want it plain
        return str(self.args[0]) if self.args else ""


class MissingExtraError(EgoTrajError, ImportError):
    """An optional dependency is missing; the message names the ``pip install egotraj[...]`` that brings it."""
