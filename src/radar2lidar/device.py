"""Device choice, seeding and CPU thread settings, in one place so every entry point agrees."""

from __future__ import annotations

import contextlib
import random
import warnings

import numpy as np
import torch


def pick_device(device: str | torch.device | None = None) -> torch.device:
    """The requested device, else CUDA when present, else CPU."""
    if device:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def set_threads(num_threads: int | None) -> None:
    """Limit torch's intra-op threads (None keeps torch's default: all cores)."""
    if num_threads:
        torch.set_num_threads(num_threads)


def seed_everything(seed: int) -> None:
    """Seed every RNG the training touches; CPU runs are then bit-for-bit repeatable."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def setup(
    seed: int, num_threads: int | None, device: str | torch.device | None = None
) -> torch.device:
    set_threads(num_threads)
    seed_everything(seed)
    dev = pick_device(device)
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    return dev


def native_bfloat16(device: torch.device) -> bool:
    """Whether `device` computes bfloat16 convolutions in hardware (CPUs with AVX-512 BF16 or
    AMX, recent GPUs); elsewhere bfloat16 is emulated and slower than float32."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return bool(
        torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """Mixed precision for the network's forward pass: 'bfloat16' runs convolutions in bfloat16
    (float32 weights, losses and optimiser), 'float32' changes nothing."""
    if precision == "float32":
        return contextlib.nullcontext()
    if not native_bfloat16(device):
        warnings.warn(
            f"{device} has no native bfloat16: training.precision=bfloat16 emulates it, about "
            "5x slower than float32 (the sim2real recipe: 28 against 5 s a step on an AMD EPYC "
            "under the same load); add --set training.precision=float32",
            stacklevel=2,
        )
    return torch.autocast(device.type, dtype=torch.bfloat16)
