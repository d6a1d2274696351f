"""The rotation-invariant place signature: low-frequency FFT magnitude of the embedding.

A yaw rotation of the vehicle is a circular shift of the polar image along its sectors, and the
magnitude of a 2-D DFT ignores circular shifts, so the signature ignores yaw (exactly for shifts
that the U-Net commutes with, see `unet.py`). The orthonormal FFT keeps signature scale
independent of image size. The published code compares these raw magnitudes under a triplet
margin of 1; `model.signature_norm=unit` (the shipped recipe's since 2026-12-25) also removes
the embedding's level and scale, under a margin scaled to match.
"""

from __future__ import annotations

import torch

from radar2lidar.vocabulary import SIGNATURE_NORMS


def fft_signature(embedding: torch.Tensor, size: int = 32, norm: str = "raw") -> torch.Tensor:
    """[B, 1, R, S] or [B, R, S] embedding -> [B, size * size] signature (float32, or float64
    for a float64 embedding). norm 'unit' sets the DC term to zero and scales each row to unit
    length: the signature then ignores the embedding's mean level and scale, as the re-rank's
    zero-mean, unit-norm correlation does (`model.signature_norm`)."""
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
    return normalised(crop.reshape(crop.shape[0], size * size), norm)


def normalised(signature: torch.Tensor, norm: str) -> torch.Tensor:
    """[B, size * size] signatures as `norm` says: 'raw' as they are, 'unit' with the DC term
    (the shifted spectrum's centre) zero and unit-length rows. Multiplies and a norm only, so
    that the ONNX graph carries it too."""
    if norm not in SIGNATURE_NORMS:
        raise ValueError(f"unknown signature norm {norm!r}; choose one of {SIGNATURE_NORMS}")
    if norm == "raw":
        return signature
    size = round(signature.shape[1] ** 0.5)
    not_dc = torch.ones(size * size, dtype=signature.dtype, device=signature.device)
    not_dc[(size // 2) * size + size // 2] = 0.0
    signature = signature * not_dc
    return signature / torch.linalg.vector_norm(signature, dim=1, keepdim=True).clamp_min(1e-12)


def low_frequency_dft(
    rings: int, sectors: int, size: int = 32
) -> tuple[torch.Tensor, torch.Tensor]:
    """The two real matrices with which `dft_signature` computes `fft_signature`.

    `left` [2 * size, rings] stacks the cosines over the sines of the ring frequencies, `right`
    [sectors, 2 * size] does the same for the sectors side by side; the frequencies are the
    -size/2 .. size/2 - 1 that `fft_signature`'s shifted crop keeps, and the ortho scale is in
    `left`. Built in float64, stored as float32.
    """
    if size > rings or size > sectors:
        raise ValueError(f"signature size {size} exceeds the {rings}x{sectors} embedding")
    freq = torch.arange(size, dtype=torch.float64) - size // 2
    ring_angle = 2 * torch.pi * torch.outer(freq, torch.arange(rings, dtype=torch.float64)) / rings
    sector_angle = (
        2 * torch.pi * torch.outer(torch.arange(sectors, dtype=torch.float64), freq) / sectors
    )
    left = torch.cat([ring_angle.cos(), ring_angle.sin()]) / (rings * sectors) ** 0.5
    right = torch.cat([sector_angle.cos(), sector_angle.sin()], dim=1)
    return left.float(), right.float()


def dft_signature(
    embedding: torch.Tensor, left: torch.Tensor, right: torch.Tensor, norm: str = "raw"
) -> torch.Tensor:
    """`fft_signature` as matrix products, for graphs without an FFT (the ONNX export).

    Only the kept frequencies are computed, and runtimes need just MatMul, which every ONNX
    runtime has and runs at full float32 accuracy (ONNX Runtime's DFT op measured 10x less
    accurate, docs/benchmarks.md). With E the embedding, C and S the cosines and sines:
    DFT(E) = (Cr - i Sr) E (Cs - i Ss), so Re = Cr E Cs - Sr E Ss and -Im = Cr E Ss + Sr E Cs.
    """
    if embedding.dim() == 4:
        embedding = embedding.squeeze(1)
    size = left.shape[0] // 2
    blocks = left @ (embedding.float() @ right)  # [B, 2 size, 2 size]: [[CEC, CES], [SEC, SES]]
    real = blocks[:, :size, :size] - blocks[:, size:, size:]
    imag = blocks[:, :size, size:] + blocks[:, size:, :size]
    return normalised(torch.sqrt(real * real + imag * imag).reshape(-1, size * size), norm)
