"""A cross-batch memory of signatures (after Wang et al., CVPR 2020): more negatives per step.

Batch-hard mining sees only the batch's frames, while a database holds thousands of places. The
memory keeps the radar and lidar signatures of the last frames the loss saw, detached, so each
anchor's hardest negative is searched among them too. It is cleared at each epoch's start, so an
epoch's steps depend only on that epoch and a resumed run continues exactly.
"""

from __future__ import annotations

import numpy as np
import torch


class SignatureMemory:
    """The last `size` frames' [2, M, D] (radar, lidar) signatures and their frame indices."""

    def __init__(self, size: int):
        if size <= 0:
            raise ValueError(f"memory size must be positive, got {size}")
        self.size = size
        self.signatures: torch.Tensor | None = None
        self.frames = np.zeros(0, np.int64)

    def clear(self) -> None:
        self.signatures, self.frames = None, np.zeros(0, np.int64)

    def push(self, radar: torch.Tensor, lidar: torch.Tensor, frames: np.ndarray) -> None:
        """Append a batch's signatures ([N, D] each, frames [N]); the oldest drop out."""
        new = torch.stack([radar, lidar]).detach().float()
        if self.signatures is not None:
            new = torch.cat([self.signatures, new], dim=1)
        self.signatures = new[:, -self.size :]
        self.frames = np.concatenate([self.frames, np.asarray(frames, np.int64)])[-self.size :]

    def negatives(
        self, xy: torch.Tensor, frames: np.ndarray, negative_radius: float
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(signatures [2, M, D], [N, M] mask of memory frames farther than the radius from
        each of `frames`), or None while the memory is empty. `xy`: every frame's position."""
        if self.signatures is None:
            return None
        device = xy.device
        here = xy[torch.as_tensor(frames, device=device)]
        there = xy[torch.as_tensor(self.frames, device=device)]
        return self.signatures, torch.cdist(here, there) > negative_radius
