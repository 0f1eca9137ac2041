"""The exceptions ikmo raises on bad input, so callers can catch them by kind.

Every class is also a ``ValueError`` (or ``FileNotFoundError``), so code that catches the
builtin keeps working.
"""

from __future__ import annotations


class IkmoError(Exception):
    """Base of every ikmo error."""


class ShapeError(IkmoError, ValueError):
    """An array has the wrong rank, size or dtype."""


class NonFiniteError(IkmoError, ValueError):
    """An input holds NaN or infinity where a number is needed."""


class DataError(IkmoError, ValueError):
    """A dataset folder, motion file or caption file is malformed."""


class CheckpointError(IkmoError, ValueError):
    """A checkpoint is missing, of another architecture, or for another dataset."""


class SpecError(IkmoError, ValueError):
    """A motion spec (prompt, keyframes, trajectory) is invalid."""


class MissingResourceError(IkmoError, FileNotFoundError):
    """A file the user must supply (weights, SMPL model, GloVe, ...) is not where we looked."""


def print_error(error: BaseException) -> None:
    """``error: <message>`` on stderr, for the command-line tools: one line however long (rich
    would wrap a long path at the terminal width, mid-message) and the message taken
    literally (it often quotes shapes such as ``[B, T, 3]``, which rich would read as markup)."""
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {escape(str(error))}", highlight=False)
