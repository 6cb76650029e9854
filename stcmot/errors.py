"""The library's one error type for user mistakes (bad recipes, files, arguments).

The CLI maps every :class:`StcmotError` to one line on stderr and exit code 2; anything else is
a bug in stcmot and keeps its traceback.
"""

from __future__ import annotations

import os


class StcmotError(Exception):
    """A user error: bad input, with where it was found and what was expected.

    Args:
        message: what is wrong and what was expected.
        file: the file the problem is in, if any.
        line: the 1-based line number in ``file``, if known.
        field: the key or column name the problem is in, if any.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | os.PathLike | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.field = field
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """``file:line: field: message`` with the parts that are known."""
        where = ""
        if self.file is not None:
            where = self.file if self.line is None else f"{self.file}:{self.line}"
        parts = [p for p in (where, self.field) if p]
        line = ": ".join([*parts, self.message])
        return " ".join(_shorten(t) for t in line.split())  # one line, no huge quoted token


MAX_TOKEN = 120  # a quoted token longer than this is shortened in messages


def _shorten(token: str) -> str:
    """A very long token of a message (a quoted line of a broken file) cut in its middle."""
    if len(token) <= MAX_TOKEN:
        return token
    return f"{token[:80]}...({len(token) - 100} characters)...{token[-20:]}"


class RecipeError(StcmotError):
    """A recipe (YAML file or command-line override) is invalid."""


class DataError(StcmotError):
    """A data set file (annotations, images, detections) is invalid or missing."""


class DataWarning(UserWarning):
    """Data that is accepted, as the official toolkits accept it, but is probably a mistake
    (an empty annotation file, ...). The CLI shows it as one ``stcmot: warning:`` line."""


class TrainingWarning(UserWarning):
    """A fit that is probably not learning (validation F1 at 0, a heatmap loss that stays where
    it started). The CLI shows it as one ``stcmot: warning:`` line."""


class RegistryError(StcmotError, KeyError):
    """An unknown or duplicate plugin name."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return self.one_line()


def did_you_mean(word: str, choices, *, cutoff: float = 0.6, quote: bool = True) -> str:
    """``"; did you mean 'a', 'b'?"`` for the choices closest to ``word``, or ``""``.

    At most three, and only those about as close as the closest (within 0.1 of its
    similarity ratio), so that one clear match is offered alone: ``synthtic`` suggests
    ``synthetic``, not also ``synthetic-tebm``.
    """
    import difflib

    choices = [str(c) for c in choices]
    scored = []
    for c in difflib.get_close_matches(str(word), choices, n=3, cutoff=cutoff):
        scored.append((difflib.SequenceMatcher(None, str(word), c).ratio(), c))
    if not scored:
        return ""
    best = scored[0][0]
    close = [c for r, c in scored if r >= best - 0.1]
    return "; did you mean " + ", ".join(repr(c) if quote else c for c in close) + "?"
