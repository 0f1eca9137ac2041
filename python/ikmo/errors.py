"""The exceptions ikmo raises on bad input, so callers can catch them by kind.

Every class is also a ``ValueError`` (or ``FileNotFoundError``), so code that catches the
builtin keeps working.
"""

from __future__ import annotations

from functools import cache


class IkmoError(Exception):
    """Base of every ikmo error."""


class ShapeError(IkmoError, ValueError):
    """An array has the wrong rank, size or dtype."""


class NonFiniteError(IkmoError, ValueError):
    """An input holds NaN or infinity where a number is needed."""


class SkeletonError(ShapeError):
    """A skeleton name ikmo does not know. A :class:`ShapeError` too, because callers caught
    unknown skeletons as shape errors before this class existed (``ikmo.skeleton`` still
    raises ``ShapeError`` for them)."""


class TooShortError(ShapeError):
    """A sequence has too few frames for the operation (processing needs two)."""


class DegenerateError(ShapeError):
    """The input is geometrically degenerate: coincident joints, a zero-length leg, a
    skeleton without the target offsets processing needs."""


class DataError(IkmoError, ValueError):
    """A dataset folder, motion file or caption file is malformed."""


class CheckpointError(IkmoError, ValueError):
    """A checkpoint is missing, of another architecture, or for another dataset."""


class SpecError(IkmoError, ValueError):
    """A motion spec (prompt, keyframes, trajectory) is invalid."""


class MissingResourceError(IkmoError, FileNotFoundError):
    """A file the user must supply (weights, SMPL model, GloVe, ...) is not where we looked."""


@cache
def _kin_error_classes() -> dict[type, type[IkmoError]]:
    """``ikmo._kin`` exception class → ikmo class; empty without the extension. Imported on
    first use: this module is imported everywhere and must stay cheap."""
    try:
        from ikmo import _kin
    except ImportError:
        return {}
    return {
        _kin.KinShapeError: ShapeError,
        _kin.KinMismatchError: ShapeError,
        _kin.KinNonFiniteError: NonFiniteError,
        _kin.KinTooShortError: TooShortError,
        _kin.KinUnknownSkeletonError: SkeletonError,
        _kin.KinDegenerateError: DegenerateError,
    }


def translate_kin_error(error: ValueError) -> IkmoError:
    """The ikmo error for an error raised by the Rust kernels (``ikmo._kin``), chosen by its
    class: NonFinite → :class:`NonFiniteError`, UnknownSkeleton → :class:`SkeletonError`,
    TooShort → :class:`TooShortError`, Degenerate → :class:`DegenerateError`, Shape and
    Mismatch → :class:`ShapeError`. The message is kept; an error that is already an
    :class:`IkmoError` is returned as it is, and any other ``ValueError`` becomes a
    :class:`ShapeError`. Raise the result ``from`` the original to keep the chain."""
    if isinstance(error, IkmoError):
        return error
    for kin_class, ikmo_class in _kin_error_classes().items():
        if isinstance(error, kin_class):
            return ikmo_class(str(error))
    return ShapeError(str(error))


def print_error(error: BaseException) -> None:
    """``error: <message>`` on stderr, for the command-line tools: one line however long (rich
    would wrap a long path at the terminal width, mid-message) and the message taken
    literally (it often quotes shapes such as ``[B, T, 3]``, which rich would read as markup)."""
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {escape(str(error))}", highlight=False)
