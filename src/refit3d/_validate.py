"""The one validation helper for point arrays, used at every public boundary."""

from __future__ import annotations

import numpy as np

from refit3d.errors import InputError

__all__ = ["as_points"]


def as_points(x: object, *, name: str = "points", min_points: int = 1, dim: int = 3) -> np.ndarray:
    """Return `x` as a new ``(N, dim) float64`` array, or raise :class:`InputError`.

    Parameters
    ----------
    x : array_like of shape (N, dim)
        Coordinates. Never modified: the result is always a copy.
    name : str
        Name of the argument or file, used in messages.
    min_points : int
        Smallest acceptable N.
    dim : int
        Expected number of columns.

    Returns
    -------
    points : ndarray of shape (N, dim), float64

    Raises
    ------
    InputError
        When `x` is not numeric, not two-dimensional, has the wrong number of columns,
        fewer than `min_points` rows, or NaN / infinite values. The message names `name`,
        the expected shape and the shape received.
    """
    try:
        a = np.array(x, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name}: expected numeric coordinates, got {type(x).__name__} ({exc})"
        ) from None
    if a.ndim != 2 or a.shape[1] != dim:
        raise InputError(f"{name}: expected an array of shape (N, {dim}), got {a.shape}")
    if a.shape[0] == 0:
        raise InputError(f"{name}: contains no points")
    if a.shape[0] < min_points:
        raise InputError(f"{name}: has {a.shape[0]} points, at least {min_points} are needed")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{name}: {int(bad.sum())} point(s) have NaN or infinite coordinates "
            f"(first at index {first})"
        )
    return a
