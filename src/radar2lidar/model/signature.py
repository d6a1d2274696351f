"""The rotation-invariant place signature: low-frequency FFT magnitude of the embedding.

A yaw rotation of the vehicle is a circular shift of the polar image along its sectors, and the
magnitude of a 2-D DFT ignores circular shifts, so the signature ignores yaw (exactly for shifts
that the U-Net commutes with, see `unet.py`). The orthonormal FFT keeps signature scale
independent of image size. No further normalisation: the triplet margin m = 1 is set for these
raw magnitudes, as in the published code.
"""

from __future__ import annotations

import torch


def fft_signature(embedding: torch.Tensor, size: int = 32) -> torch.Tensor:
    """[B, 1, R, S] or [B, R, S] embedding -> [B, size * size] signature (float32, or float64
    for a float64 embedding)."""
    if embedding.dim() == 4:
        embedding = embedding.squeeze(1)
    r, s = embedding.shape[-2:]
    if size > r or size > s:
        raise ValueError(f"signature size {size} exceeds the {r}x{s} embedding")
    spectrum = torch.fft.fft2(
        embedding.to(torch.promote_types(embedding.dtype, torch.float32)), norm="ortho"
    ).abs()
    spectrum = torch.fft.fftshift(spectrum, dim=(-2, -1))
    r0, s0 = r // 2 - size // 2, s // 2 - size // 2
    crop = spectrum[..., r0 : r0 + size, s0 : s0 + size]
    return crop.reshape(crop.shape[0], size * size)
