"""Device choice, seeding and CPU thread settings, in one place so every entry point agrees."""

from __future__ import annotations

import random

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


def setup(seed: int, num_threads: int | None, device: str | None = None) -> torch.device:
    set_threads(num_threads)
    seed_everything(seed)
    dev = pick_device(device)
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    return dev
