"""Signatures from a trained run: the one object evaluation, localisation and the demo use.

A joint run embeds both sensors (with the modality's own network for the separate variants);
a DiSCO run's single network serves whichever modality is asked, so radar-to-lidar evaluation
pairs a disco-radar embedder (queries) with a disco-lidar embedder (database).
"""

from __future__ import annotations

import json
import zipfile
import zlib
from pathlib import Path

import numpy as np
import torch
from pydantic import ValidationError
from safetensors import SafetensorError, safe_open

from radar2lidar.config import ModelConfig, Radar2LidarConfig
from radar2lidar.device import pick_device
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import savez_atomic
from radar2lidar.model.checkpoint import (
    MODEL_FILE,
    latest_checkpoint,
    load_weights,
    read_run_config,
    refuse_pickle,
)
from radar2lidar.model.ensemble import NetworkEnsemble, build_network, member_networks
from radar2lidar.model.fusion import fold_batchnorm
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.preprocessing.store import PreparedSequence
from radar2lidar.vocabulary import TRAINING_METHODS, check_modality


class Embedder:
    """A trained network in eval mode, turning float32 polar images into signatures.

    It holds a copy of the network with BatchNorm folded into the convolutions (inference only).
    An ensemble's embeddings hold each member's rings in turn (`model.ensemble`).
    """

    def __init__(
        self,
        network: PlaceNetwork | NetworkEnsemble,
        method: str,
        device: torch.device,
        shape: tuple,
    ):
        self.network = fold_batchnorm(network).to(device)
        self.method = method
        self.device = device
        self.shape = tuple(shape)  # (rings, sectors) the network was trained on
        self.members = len(member_networks(self.network))
        self.embedding_shape = (self.members * self.shape[0], self.shape[1])
        self.weights: Path | None = None  # the file it was loaded from, for cache keys
        self.config: Radar2LidarConfig | None = None  # the run's settings, when loaded from one

    def _batches(self, images: np.ndarray, batch_size: int):
        images = np.asarray(images, np.float32)
        if images.ndim != 3 or images.shape[1:] != self.shape:
            want = f"[N, {self.shape[0]}, {self.shape[1]}]"
            raise ValueError(f"images must be {want}, got {list(images.shape)}")
        for i in range(0, len(images), batch_size):
            yield torch.from_numpy(images[i : i + batch_size]).to(self.device)

    @torch.inference_mode()
    def signatures(self, images: np.ndarray, modality: str, batch_size: int = 256) -> np.ndarray:
        """float32 [N, R, S] images -> float32 [N, signature_dim] signatures."""
        check_modality(modality)
        out = [self.network.signature(b, modality).cpu() for b in self._batches(images, batch_size)]
        return (
            torch.cat(out).numpy() if out else np.zeros((0, self.network.signature_dim), np.float32)
        )

    @torch.inference_mode()
    def embeddings(self, images: np.ndarray, modality: str, batch_size: int = 256) -> np.ndarray:
        """float32 [N, R, S] images -> float32 [N, *embedding_shape] U-Net embeddings."""
        check_modality(modality)
        out = [
            self.network.embed(b, modality)[:, 0].cpu() for b in self._batches(images, batch_size)
        ]
        return torch.cat(out).numpy() if out else np.zeros((0, *self.embedding_shape), np.float32)

    @torch.inference_mode()
    def embeddings_and_signatures(
        self, images: np.ndarray, modality: str, batch_size: int = 256
    ) -> tuple[np.ndarray, np.ndarray]:
        """Both from one forward pass (the signature is the embedding's FFT magnitude):
        ([N, *embedding_shape] embeddings, [N, signature_dim] signatures)."""
        check_modality(modality)
        emb, sig = [], []
        for b in self._batches(images, batch_size):
            e = self.network.embed(b, modality)
            emb.append(e[:, 0].float().cpu())
            sig.append(self.network.signature_of(e).cpu())
        if not emb:
            return np.zeros((0, *self.embedding_shape), np.float32), np.zeros(
                (0, self.network.signature_dim), np.float32
            )
        return torch.cat(emb).numpy(), torch.cat(sig).numpy()


def _resolve(path: Path) -> tuple[Path, Path]:
    """(run dir, checkpoint dir) from either a run dir or one of its epoch directories."""
    path = Path(path)
    if path.is_file():
        refuse_pickle(path)
        raise DatasetError(path, "is a file; give the training run's directory (or an epoch's)")
    if (path / MODEL_FILE).is_file():
        return path.parent.parent, path
    ckpt = latest_checkpoint(path)
    if ckpt is None:
        raise DatasetError(path, "no finished checkpoint here (is it a training run directory?)")
    return path, ckpt


def load_embedder(run_dir: Path, device: str | None = None) -> Embedder:
    """Load a run's latest checkpoint (or a given epoch directory) for inference."""
    run, ckpt = _resolve(Path(run_dir))
    cfg = read_run_config(run)
    weights = ckpt / MODEL_FILE
    refuse_pickle(weights)
    try:
        with safe_open(str(weights), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError) as e:
        raise DatasetError(weights, f"not a readable safetensors file ({e})") from e
    saved_model = json.loads(meta.get("model_config", "{}"))
    if saved_model:  # today's defaults fill the settings added after the weights were saved
        try:
            saved = ModelConfig(**saved_model)
        except ValidationError as e:
            raise DatasetError(weights, f"unreadable model settings in its metadata ({e})") from e
        if saved.weights_settings() != cfg.model.weights_settings():
            raise DatasetError(
                weights,
                f"trained with model settings {saved.weights_settings()}, but "
                f"{run / 'config.yaml'} says {cfg.model.weights_settings()}",
            )
    method = meta.get("method", cfg.training.method)
    if method != cfg.training.method:
        raise DatasetError(
            weights, f"weights are for method {method!r}, the config says {cfg.training.method!r}"
        )
    network = build_network(cfg.model, method)
    load_weights(weights, network)
    shape = (cfg.representation.rings, cfg.representation.sectors)
    embedder = Embedder(network, method, pick_device(device), shape)
    embedder.weights = weights
    embedder.config = cfg
    return embedder


def embed_sequence(
    embedder: Embedder, seq: PreparedSequence, batch_size: int = 256
) -> dict[str, np.ndarray]:
    """Radar and lidar signatures of every frame, with poses and timestamps."""
    return {
        "radar": embedder.signatures(seq.radar_images(), "radar", batch_size),
        "lidar": embedder.signatures(seq.lidar_images(), "lidar", batch_size),
        "poses": np.asarray(seq.poses, np.float64),
        "timestamps": np.asarray(seq.timestamps, np.int64),
    }


def save_signatures(
    path: Path,
    sigs: dict[str, np.ndarray],
    method: str,
    name: str,
    signature_size: int,
    members: int = 1,
) -> None:
    """One npz that `np.load(path)` opens without pickles, with the settings that shape it."""
    meta = {"method": np.array(method), "name": np.array(name)}
    meta["signature_size"] = np.array(signature_size, np.int64)
    meta["members"] = np.array(members, np.int64)
    savez_atomic(path, **meta, **sigs)


SIGNATURE_KEYS = ("radar", "lidar", "poses", "timestamps", "method", "signature_size")


def load_signatures(path: Path) -> dict[str, np.ndarray]:
    """A signature bank from `save_signatures`, checked as untrusted input: no pickles, and
    every array's shape and dtype agree with the recorded frame count and signature size."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            bank = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError) as e:
        raise DatasetError(path, f"not a readable signature bank ({e})") from e
    missing = [k for k in SIGNATURE_KEYS if k not in bank]
    if missing:
        raise DatasetError(path, f"not a signature bank: missing {missing}")
    size, method = bank["signature_size"], str(bank["method"])
    members = bank.get("members", np.array(1))  # banks written before ensembles: one network
    for key, value, most in (("signature_size", size, 4096), ("members", members, 64)):
        if value.shape != () or value.dtype.kind not in "iu" or not 0 < value <= most:
            raise DatasetError(path, f"{key} {value.tolist()!r} is not an integer in 1..{most}")
    if method not in TRAINING_METHODS:
        raise DatasetError(path, f"method {method!r} is not one of {TRAINING_METHODS}")
    if bank["timestamps"].ndim != 1:
        raise DatasetError(path, f"timestamps have shape {bank['timestamps'].shape}, not [N]")
    n, d = len(bank["timestamps"]), int(members) * int(size) ** 2
    want = {"radar": ((n, d), "f"), "lidar": ((n, d), "f"), "poses": ((n, 3), "f")}
    want["timestamps"] = ((n,), "iu")
    for key, (shape, kinds) in want.items():
        a = bank[key]
        if a.shape != shape or a.dtype.kind not in kinds:
            kind = "floats" if kinds == "f" else "integers"
            problem = f"{key} is {a.dtype} {list(a.shape)}, expected {kind} {list(shape)}"
            raise DatasetError(path, problem)
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise DatasetError(path, f"{key} holds NaN or infinite values")
    return bank
