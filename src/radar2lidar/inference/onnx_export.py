"""ONNX export of the folded inference network: what a robot-side C++ or ROS 2 node loads.

The graph maps float32 polar images [batch, rings, sectors] to the signature [batch, size**2]
and the U-Net embedding [batch, rings, sectors] (for re-ranking and yaw), with a dynamic batch
dimension. The modality is baked in: a shared network serves both sensors with one file, a
separate-variant run exports one file per sensor. The FFT signature is written as two fixed
matrix products (`model.signature.dft_signature`), so the graph needs only standard operators.
An ensemble's graph holds every member's U-Net and joins their outputs as `model.ensemble`
does: its signature is [batch, members * size**2] and its embedding [batch, members * rings,
sectors].

onnx, onnxscript (torch's exporter) and onnxruntime (the check) are the optional `onnx` extra.
`radar2lidar export` writes a model only after onnx.checker passes it (`to_onnx`) and
onnxruntime's outputs agree with `Embedder`'s (`check_against_embedder`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import warnings
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from radar2lidar import __version__
from radar2lidar.errors import Radar2LidarError
from radar2lidar.inference.embedder import Embedder
from radar2lidar.model.ensemble import joined_signatures, member_networks
from radar2lidar.model.signature import dft_signature, low_frequency_dft
from radar2lidar.vocabulary import MODALITIES, check_modality

if TYPE_CHECKING:
    import onnx

INPUT = "polar_image"
OUTPUTS = ("signature", "embedding")
BATCH = "batch"
# opset 18 runs on onnxruntime >= 1.14 (2023); the graph needs nothing newer
OPSET = 18
TOLERANCE = 1e-4  # the most |onnxruntime - PyTorch| an export may differ by, on any output
INSTALL_HINT = "pip install 'radar2lidar[onnx]'"


def require_onnx() -> None:
    """Fail with the install command when the optional `onnx` extra is missing."""
    for name in ("onnx", "onnxscript", "onnxruntime"):
        try:
            __import__(name)
        except ImportError as e:
            raise Radar2LidarError(
                f"ONNX export needs the optional 'onnx' extra ({name} is not installed): "
                f"{INSTALL_HINT}"
            ) from e


def served_modalities(embedder: Embedder, modality: str | None) -> tuple[str, ...]:
    """The sensors one exported graph serves: both for a single network, else the one asked."""
    if modality is not None:
        check_modality(modality)
    if embedder.network.radar_input != "as_prepared":
        raise Radar2LidarError(
            f"{embedder.weights}: its radar branch first applies model.radar_input="
            f"{embedder.network.radar_input!r}, which the ONNX graph does not carry yet"
        )
    if not embedder.network.separate:
        return MODALITIES
    if modality is None:
        raise Radar2LidarError(
            f"{embedder.weights}: this run has one network per sensor; choose one with "
            "--modality radar or --modality lidar (and export the other to a second file)"
        )
    return (modality,)


class SignatureGraph(nn.Module):
    """One sensor's folded U-Net (one per ensemble member) and the signature, as the exported
    graph computes them."""

    def __init__(self, embedder: Embedder, modality: str):
        super().__init__()
        self.unets = nn.ModuleList(
            copy.deepcopy(member.net(modality)).cpu().eval()
            for member in member_networks(embedder.network)
        )
        left, right = low_frequency_dft(*embedder.shape, embedder.network.signature_size)
        self.register_buffer("left", left)
        self.register_buffer("right", right)
        self.signature_norm = embedder.network.signature_norm

    def forward(self, polar_image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        embeddings = [unet(polar_image.unsqueeze(1))[:, 0] for unet in self.unets]
        norm = self.signature_norm
        signatures = [dft_signature(e, self.left, self.right, norm) for e in embeddings]
        return joined_signatures(signatures), torch.cat(embeddings, dim=1)


def _metadata(embedder: Embedder, modalities: tuple[str, ...]) -> dict[str, str]:
    """What a node needs besides the graph: the grid its input must be drawn on, and provenance."""
    meta = {
        "radar2lidar_version": __version__,
        "method": embedder.method,
        "modalities": ",".join(modalities),
        "rings": str(embedder.shape[0]),
        "sectors": str(embedder.shape[1]),
        "signature_size": str(embedder.network.signature_size),
        "members": str(embedder.members),
    }
    if embedder.config is not None:
        meta["variant"] = embedder.config.model.variant
        meta["representation"] = json.dumps(embedder.config.representation.model_dump(mode="json"))
    if embedder.weights is not None:  # its digest, not its path on this machine
        meta["weights_sha256"] = hashlib.sha256(embedder.weights.read_bytes()).hexdigest()
    return meta


def export_graph(
    graph: nn.Module, example: torch.Tensor, padded_conv: bool = True
) -> onnx.ModelProto:
    """torch's dynamo exporter with a dynamic batch dimension, quiet (its chatter about
    deprecations and torchvision's absence concerns torch's code, not the user's).

    `padded_conv` traces with gradients on, so that CircularConv3x3 takes its padded-copy
    branch, which exports as Concat + Conv; its no-gradient branch (in-place edge sums) exports
    as ScatterND between Transposes, which onnxruntime ran 2-4x slower (docs/benchmarks.md).
    """
    registry_log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry_log.level
    registry_log.setLevel(logging.ERROR)
    try:
        with torch.set_grad_enabled(padded_conv), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                graph,
                (example,),
                input_names=[INPUT],
                output_names=list(OUTPUTS),
                opset_version=OPSET,
                dynamic_shapes={"polar_image": {0: torch.export.Dim(BATCH)}},
                dynamo=True,
                external_data=False,
                verbose=False,
            )
    finally:
        registry_log.setLevel(level)
    return program.model_proto


def to_onnx(embedder: Embedder, modality: str | None = None) -> onnx.ModelProto:
    """The checked ONNX model of `embedder` for `modality` (None: a shared network's both)."""
    require_onnx()
    import onnx

    modalities = served_modalities(embedder, modality)
    graph = SignatureGraph(embedder, modalities[0])
    model = export_graph(graph, torch.zeros(2, *embedder.shape))  # 2: 1 would be specialised
    model.doc_string = (
        f"radar2lidar {embedder.method} network, {'/'.join(modalities)}: {INPUT} float32 "
        f"[{BATCH}, rings, sectors] polar image in [0, 1] -> {OUTPUTS[0]} float32 "
        f"[{BATCH}, members * signature_size**2], {OUTPUTS[1]} float32 "
        f"[{BATCH}, members * rings, sectors]"
    )
    onnx.helper.set_model_props(model, _metadata(embedder, modalities))
    onnx.checker.check_model(model, full_check=True)
    return model


def onnx_session(model: onnx.ModelProto | bytes | str, threads: int = 0):
    """An onnxruntime CPU session (threads 0: onnxruntime's default, every core)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.log_severity_level = 3  # errors only
    blob = model.SerializeToString() if hasattr(model, "SerializeToString") else model
    return ort.InferenceSession(blob, options, providers=["CPUExecutionProvider"])


def max_differences(
    session, embedder: Embedder, images: np.ndarray, modality: str
) -> dict[str, float]:
    """max |onnxruntime - Embedder| of each output on float32 [N, rings, sectors] `images`."""
    signature, embedding = session.run(list(OUTPUTS), {INPUT: np.asarray(images, np.float32)})
    want = embedder.embeddings_and_signatures(images, modality)
    return {
        OUTPUTS[0]: float(np.abs(signature - want[1]).max()),
        OUTPUTS[1]: float(np.abs(embedding - want[0]).max()),
    }


def check_against_embedder(
    model: onnx.ModelProto, embedder: Embedder, modality: str | None = None, frames: int = 5
) -> dict[str, float]:
    """Run `model` in onnxruntime on random images; refuse it if it strays past TOLERANCE."""
    served = served_modalities(embedder, modality)[0]
    images = np.random.default_rng(0).random((frames, *embedder.shape), dtype=np.float32)
    diffs = max_differences(onnx_session(model), embedder, images, served)
    worst = max(diffs.values())
    if not worst <= TOLERANCE:
        raise Radar2LidarError(
            f"the exported graph differs from PyTorch by {worst:.3g} (> {TOLERANCE:g}) under "
            "onnxruntime; nothing was written"
        )
    return diffs
