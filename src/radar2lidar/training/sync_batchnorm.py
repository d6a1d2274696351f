"""BatchNorm whose training statistics span every rank, on CPU (gloo) as well as on CUDA.

torch.nn.SyncBatchNorm synchronises only GPU inputs (torch 2.13 raises ValueError for CPU
tensors). `GlobalBatchNorm2d` does the same on CPU with two differentiable all-reduces per
layer, the sum and then the centred sum of squares, so a batch split over ranks is normalised
exactly as one process normalises the whole batch, and autograd carries the gradient of the
shared statistics back to every rank. Eval mode, and a single process, use plain BatchNorm.

Those all-reduces run again in backward, and gloo pairs collectives by the order each rank
issues them. Autograd may run independent branches (the radar and lidar nets of the separate
variant) in another order on another rank (measured with two all_gathers: swapped on one rank,
wrong gradients, no error), so `CollectiveOrder` chains every reduce of a forward pass to the
one before it, which makes backward issue them in exactly the reverse order everywhere.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import nn

from radar2lidar.training.collectives import all_reduce


def _spans_ranks() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


class CollectiveOrder:
    """Differentiable all-reduces whose backward passes run in reverse forward order."""

    def __init__(self) -> None:
        self.last: torch.Tensor | None = None

    def reset(self, *_: object) -> None:
        """Start a new forward pass (a forward pre-hook of the network)."""
        self.last = None

    def all_reduce(self, t: torch.Tensor) -> torch.Tensor:
        if self.last is not None:
            t = t + 0.0 * self.last  # a zero that makes this reduce depend on the previous one
        out = all_reduce(t)
        self.last = out[0]
        return out


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d over the union of all ranks' batches in training mode."""

    order: CollectiveOrder  # shared by every layer of one network (`synchronise_batchnorm`)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and _spans_ranks()):
            return super().forward(x)
        shape = (1, -1, 1, 1)
        xf = x.to(torch.promote_types(x.dtype, torch.float32))  # bfloat16 -> float32
        dims = (0, 2, 3)
        count = torch.tensor([x.numel() // x.shape[1]], dtype=torch.float64, device=x.device)
        total = self.order.all_reduce(torch.cat([xf.sum(dims, dtype=torch.float64), count]))
        n = total[-1].detach()  # the count: no gradient
        mean = (total[:-1] / n).to(xf.dtype)
        centred = xf - mean.view(shape)
        var = self.order.all_reduce(centred.square().sum(dims)) / n.to(xf.dtype)
        y = centred * torch.rsqrt(var + self.eps).view(shape)
        if self.affine:
            y = y * self.weight.view(shape) + self.bias.view(shape)
        if self.track_running_stats:
            self._update_running(mean.detach(), var.detach(), float(n))
        return y.to(x.dtype)

    @torch.no_grad()
    def _update_running(self, mean: torch.Tensor, var: torch.Tensor, n: float) -> None:
        """As F.batch_norm: momentum average (cumulative when momentum is None), unbiased var."""
        self.num_batches_tracked.add_(1)
        f = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
        self.running_mean.mul_(1 - f).add_(mean, alpha=f)
        self.running_var.mul_(1 - f).add_(var * (n / max(n - 1, 1.0)), alpha=f)


def synchronise_batchnorm(module: nn.Module, device: torch.device) -> nn.Module:
    """Every BatchNorm2d of `module` with statistics over all ranks: torch.nn.SyncBatchNorm on
    CUDA, GlobalBatchNorm2d elsewhere. Parameters and buffers are kept, so are state-dict keys."""
    if device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(module)
    order = CollectiveOrder()
    module.register_forward_pre_hook(order.reset)
    _replace(module, order, device)
    return module


def _replace(module: nn.Module, order: CollectiveOrder, device: torch.device) -> None:
    for name, child in module.named_children():
        if type(child) is nn.BatchNorm2d:
            new = GlobalBatchNorm2d(
                child.num_features, child.eps, child.momentum, child.affine,
                child.track_running_stats, device=device, dtype=child.running_mean.dtype,
            )  # fmt: skip
            new.load_state_dict(child.state_dict())
            new.train(child.training)
            new.order = order
            setattr(module, name, new)
        else:
            _replace(child, order, device)
