"""The network's weights averaged over the steps of the later epochs (stochastic weight averaging,
Izmailov et al. 2018; dense, as SWAD averages for unseen domains, Cha et al. 2021).

A training ends at one point of a noisy trajectory; the uniform average of the points it passed
lies in a flatter region of the loss, which holds better when the input shifts (real radar for a
network trained on simulation). BatchNorm's statistics are estimated afterwards for the averaged
weights (the trainer's `recalibrate_batchnorm`), so only parameters are averaged.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class WeightAverage:
    """The running uniform average of a network's parameters, one `update` per step."""

    def __init__(self, net: nn.Module, steps: int = 0):
        self.steps = steps
        self.params = {n: p.detach().clone() for n, p in net.named_parameters()}

    def update(self, net: nn.Module) -> None:
        self.steps += 1
        with torch.no_grad():
            for n, p in net.named_parameters():
                self.params[n].add_(p.detach() - self.params[n], alpha=1.0 / self.steps)

    def network(self, net: nn.Module) -> nn.Module:
        """A copy of `net` holding the averaged parameters (and, until re-estimated, net's
        BatchNorm statistics)."""
        averaged = copy.deepcopy(net)
        with torch.no_grad():
            for n, p in averaged.named_parameters():
                p.copy_(self.params[n])
        return averaged
