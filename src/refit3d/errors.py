"""Error types of refit3d: bad input raises :class:`InputError` (exit status 2)."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input: the message names the file or argument and what is wrong with it.

    The command line turns it into a one-line message and exit status 2.
    """
