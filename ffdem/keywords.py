"""Checking keyword options by name: unknown names fail with the closest valid one.

Every options dataclass of ffdem (:mod:`ffdem.solvers.registry`,
:mod:`ffdem.analyses.options`) is filled from keywords through
:func:`check_known`, so a misspelled option is an :class:`~ffdem.errors.InputError`
that names it and suggests what was probably meant, instead of being ignored.
This module sits at the bottom of the layers with :mod:`ffdem.errors`.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

from .errors import InputError


def suggestion(name: str, valid: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest valid name, or ``""`` when none is close."""
    close = difflib.get_close_matches(name, sorted(valid), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_known(
    given: Iterable[str], valid: Iterable[str], what: str, also: Iterable[str] = ()
) -> None:
    """Raise :class:`InputError` naming the keywords of ``given`` not in ``valid``.

    Parameters
    ----------
    given : keyword names passed
    valid : keyword names accepted
    what : str
        How the message names the options, e.g. ``"solve options"``.
    also : keyword names
        Names the caller takes itself before this check (``method``, ``steps``
        and ``tol`` of :func:`ffdem.solve`): they are suggested and listed with
        ``valid``, so that a misspelling of one of them gets its right name,
        but are not accepted here.
    """
    valid = set(valid)
    unknown = sorted(set(given) - valid)
    if unknown:
        listed = valid | set(also)
        raise InputError(
            f"unknown {what} {unknown}{_suggestions(unknown, listed)} "
            f"(valid: {', '.join(sorted(listed))})"
        )


def _suggestions(unknown: list[str], valid: set[str]) -> str:
    """:func:`suggestion` for one unknown name; ``"; 'a': did you mean 'b'?"`` per name for more."""
    if len(unknown) == 1:
        return suggestion(unknown[0], valid)
    hints = {name: suggestion(name, valid) for name in unknown}
    return "".join(f"; {name!r}: {hint[2:]}" for name, hint in hints.items() if hint)
