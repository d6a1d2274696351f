"""The trainable model: one shared U-Net (the paper's joint model), two separate ones (ablation,
Fig. 4C, with or without the transformation loss), or one single-sensor net for DiSCO.

`PlaceNetwork.nets` holds either {'shared': UNet} or {'radar': UNet, 'lidar': UNet}; the state
dict keys say which, so a checkpoint cannot be loaded into the wrong variant silently.
"""

from __future__ import annotations

import torch
from torch import nn

from radar2lidar.config import ModelConfig
from radar2lidar.model.radar_input import radar_input
from radar2lidar.model.signature import fft_signature
from radar2lidar.model.unet import UNet
from radar2lidar.vocabulary import MODALITIES, check_modality


class PlaceNetwork(nn.Module):
    """Images -> embeddings -> FFT signatures, for the radar and lidar branches."""

    def __init__(self, cfg: ModelConfig, method: str = "joint"):
        super().__init__()
        self.signature_size, self.signature_norm = cfg.signature_size, cfg.signature_norm
        self.signature_dim = cfg.signature_size**2  # values a signature holds
        self.radar_input = cfg.radar_input
        self.separate = method == "joint" and cfg.variant != "shared"
        names = MODALITIES if self.separate else ("shared",)
        self.nets = nn.ModuleDict({n: UNet(cfg.base_channels, cfg.circular_padding) for n in names})
        # channels-last: measured 1.3-1.9x faster inference, 1.1x faster training on CPU
        # (docs/benchmarks.md); values are unchanged up to float rounding.
        self.to(memory_format=torch.channels_last)

    def net(self, modality: str) -> UNet:
        return self.nets[check_modality(modality) if self.separate else "shared"]

    def network_input(self, images: torch.Tensor, modality: str) -> torch.Tensor:
        """[B, R, S] or [B, 1, R, S] -> [B, 1, R, S], radar as `model.radar_input` says."""
        if images.dim() == 3:
            images = images.unsqueeze(1)
        return radar_input(images, self.radar_input) if modality == "radar" else images

    def _embed_input(self, images: torch.Tensor, modality: str) -> torch.Tensor:
        return self.net(modality)(images.contiguous(memory_format=torch.channels_last))

    def embed(self, images: torch.Tensor, modality: str) -> torch.Tensor:
        """[B, R, S] or [B, 1, R, S] -> [B, 1, R, S]."""
        return self._embed_input(self.network_input(images, modality), modality)

    def signature_of(self, embeddings: torch.Tensor) -> torch.Tensor:
        """The signatures of embeddings [B, 1, R, S], as the model's config says."""
        return fft_signature(embeddings, self.signature_size, self.signature_norm)

    def signature(self, images: torch.Tensor, modality: str) -> torch.Tensor:
        return self.signature_of(self.embed(images, modality))

    def signatures_joint(
        self, radar: torch.Tensor, lidar: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Both modalities' signatures; the shared net sees them in one batch (one BN batch)."""
        if self.separate:
            return self.signature(radar, "radar"), self.signature(lidar, "lidar")
        both = torch.cat([self.network_input(radar, "radar"), self.network_input(lidar, "lidar")])
        sig = self.signature_of(self._embed_input(both, "shared"))
        return sig[: len(radar)], sig[len(radar) :]

    def forward(
        self, radar: torch.Tensor | None = None, lidar: torch.Tensor | None = None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Signatures of the modalities given (both: `signatures_joint`). Training calls the
        network through here because DistributedDataParallel hooks only `forward`."""
        if radar is not None and lidar is not None:
            return self.signatures_joint(radar, lidar)
        return (
            None if radar is None else self.signature(radar, "radar"),
            None if lidar is None else self.signature(lidar, "lidar"),
        )
