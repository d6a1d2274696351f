"""The differentiable collectives training uses, from torch.distributed.nn.functional.

torch 2.13 marks them deprecated in favour of torch.distributed._functional_collectives, a
private module; they remain the public autograd-aware collectives, so their FutureWarning (one
per call, every step) is silenced here and only for these calls.
"""

from __future__ import annotations

import warnings

import torch
import torch.distributed.nn.functional as dist_fn

_DEPRECATED = r"torch\.distributed\.nn\.functional\.\w+ is deprecated"


def all_reduce(t: torch.Tensor) -> torch.Tensor:
    """The sum of `t` over ranks; backward sums the ranks' gradients."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", _DEPRECATED, FutureWarning)
        return dist_fn.all_reduce(t)


def all_gather(x: torch.Tensor) -> torch.Tensor:
    """All ranks' `x` concatenated in rank order; backward returns each rank its share."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", _DEPRECATED, FutureWarning)
        return torch.cat(dist_fn.all_gather(x))
