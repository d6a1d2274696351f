"""The cross-batch memory keeps the newest frames and marks as negatives only far ones."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from radar2lidar.training.memory import SignatureMemory


def test_keeps_the_newest_frames_and_masks_by_distance():
    memory = SignatureMemory(5)
    xy = torch.tensor([[0.0, 0.0], [3.0, 0.0], [10.0, 0.0], [0.0, 20.0]], dtype=torch.float64)
    assert memory.negatives(xy, np.array([0]), 5.0) is None  # empty: nothing to add
    for step in range(3):
        radar = torch.full((2, 4), float(step), requires_grad=True)
        memory.push(radar, -radar, np.array([step, 3]))
    assert memory.frames.tolist() == [3, 1, 3, 2, 3]  # the first push's frame 0 dropped out
    stored, negative = memory.negatives(xy, np.array([0, 2]), 5.0)
    assert stored.shape == (2, 5, 4) and not stored.requires_grad
    assert stored[0, :, 0].tolist() == [0.0, 1.0, 1.0, 2.0, 2.0]
    assert (stored[1] == -stored[0]).all()  # lidar is the second modality
    assert negative.tolist() == [[True, False, True, True, True], [True, True, True, False, True]]
    memory.clear()
    assert memory.negatives(xy, np.array([0]), 5.0) is None


def test_size_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        SignatureMemory(0)
