"""Several networks trained apart (seeds training.seed, + 1, ...) as one model (issue 22).

Seeds of one recipe agree on simulation and differ on real radar by several scans, and no
simulated check tells them apart (docs/benchmarks.md, "Two seeds as one model"); averaging
independent trainings narrows that spread. The signature is the members' side by side, each
times 1/sqrt(M), so unit signatures stay unit length; the embedding is theirs stacked along the
ring axis, so the re-rank's correlation at each shift is the sum of the members'. Everything
downstream (banks, indexes, re-ranks, the ONNX graph) then sees one model with a longer
signature and more rings.
"""

from __future__ import annotations

import torch
from torch import nn

from radar2lidar.config import ModelConfig
from radar2lidar.model.network import PlaceNetwork


def joined_signatures(parts: list[torch.Tensor]) -> torch.Tensor:
    """The members' [B, D] signatures as one [B, M * D] signature."""
    return torch.cat(parts, dim=1) * len(parts) ** -0.5


class NetworkEnsemble(nn.Module):
    """`PlaceNetwork`'s inference interface over `model.members` networks."""

    def __init__(self, cfg: ModelConfig, method: str = "joint"):
        super().__init__()
        single = cfg.model_copy(update={"members": 1})
        self.members = nn.ModuleList(PlaceNetwork(single, method) for _ in range(cfg.members))
        first = self.members[0]
        self.signature_size, self.signature_norm = first.signature_size, first.signature_norm
        self.radar_input, self.separate = first.radar_input, first.separate
        self.signature_dim = cfg.members * first.signature_dim

    def embed(self, images: torch.Tensor, modality: str) -> torch.Tensor:
        """[B, R, S] or [B, 1, R, S] -> [B, 1, M * R, S]."""
        return torch.cat([m.embed(images, modality) for m in self.members], dim=-2)

    def signature_of(self, embeddings: torch.Tensor) -> torch.Tensor:
        """[B, 1, M * R, S] embeddings -> [B, M * signature_size**2] signatures."""
        parts = embeddings.chunk(len(self.members), dim=-2)
        pairs = zip(self.members, parts, strict=True)
        return joined_signatures([m.signature_of(e) for m, e in pairs])

    def signature(self, images: torch.Tensor, modality: str) -> torch.Tensor:
        return self.signature_of(self.embed(images, modality))


def build_network(cfg: ModelConfig, method: str = "joint") -> PlaceNetwork | NetworkEnsemble:
    """The network a run's weights load into: one, or an ensemble of `model.members`."""
    return PlaceNetwork(cfg, method) if cfg.members == 1 else NetworkEnsemble(cfg, method)


def member_networks(network: PlaceNetwork | NetworkEnsemble) -> list[PlaceNetwork]:
    return list(network.members) if isinstance(network, NetworkEnsemble) else [network]
