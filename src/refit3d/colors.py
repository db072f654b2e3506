"""The fragment palette: one distinct colour per fragment, the same in every output."""

from __future__ import annotations

import numpy as np

__all__ = ["palette"]

# Tableau-20-like qualitative colours, then golden-angle hues for more fragments.
_BASE = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    [174, 199, 232], [255, 187, 120], [152, 223, 138], [255, 152, 150], [197, 176, 213],
    [196, 156, 148], [247, 182, 210], [199, 199, 199], [219, 219, 141], [158, 218, 229],
], dtype=np.uint8)


def palette(n: int) -> np.ndarray:
    """`n` distinct RGB colours, ``(n, 3) uint8``; colour i never depends on n."""
    if n <= len(_BASE):
        return _BASE[:n].copy()
    import colorsys

    extra = [colorsys.hsv_to_rgb((i * 0.618033988749895) % 1.0, 0.65, 0.9)
             for i in range(n - len(_BASE))]
    return np.vstack([_BASE, (np.asarray(extra) * 255).round().astype(np.uint8)])
