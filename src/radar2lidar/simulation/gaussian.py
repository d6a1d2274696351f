"""`scipy.ndimage.gaussian_filter1d` in numpy, bit for bit: scipy.ndimage takes a third of a
second to import, in `simulate`'s main process and in each of its workers.

The same kernel and the same sums in the same order as scipy's `correlate1d` for a symmetric
kernel (the centre tap, then the pairs of taps from the outermost in), so the outputs are equal
to the last bit; `tests/test_simulation_fast_paths.py` holds them to it.
"""

from __future__ import annotations

import numpy as np

# scipy.ndimage's boundary modes as numpy.pad calls them
_PAD_MODES = {"reflect": "symmetric", "nearest": "edge", "wrap": "wrap"}


def gaussian_filter1d(
    x: np.ndarray, sigma: float, axis: int = -1, mode: str = "reflect", truncate: float = 4.0
) -> np.ndarray:
    """x (as float64) smoothed along `axis` by a Gaussian of `sigma` samples, cut at
    `truncate` sigmas, the ends extended by `mode` ('reflect', 'nearest' or 'wrap')."""
    radius = int(truncate * float(sigma) + 0.5)
    taps = np.exp(-0.5 / (sigma * sigma) * np.arange(-radius, radius + 1) ** 2)
    taps = taps / taps.sum()
    line = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    n = line.shape[-1]
    padded = np.pad(line, [(0, 0)] * (line.ndim - 1) + [(radius, radius)], mode=_PAD_MODES[mode])
    out = padded[..., radius : radius + n] * taps[radius]
    for j in range(radius, 0, -1):
        left = padded[..., radius - j : radius - j + n]
        right = padded[..., radius + j : radius + j + n]
        out += (left + right) * taps[radius - j]
    return np.moveaxis(out, -1, axis)
