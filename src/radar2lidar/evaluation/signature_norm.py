"""How Joint's signatures are compared (`evaluation.joint_signature_norm`).

The re-rank compares embeddings made zero-mean and unit-length (`rerank.unit_images`), so it
ignores the embedding's mean level and scale; the raw signature keeps both, as its DC term and
its length. 'unit' gives the signature the re-rank's invariances: the DC term set to zero and
each row scaled to unit length. Euclidean distance on unit rows ranks as the cosine does, so
every index searches them unchanged. numpy only: the model's torch stays out of evaluation.
"""

from __future__ import annotations

import numpy as np

from radar2lidar.vocabulary import SIGNATURE_NORMS


def dc_position(size: int) -> int:
    """Where `model.signature.fft_signature` keeps the DFT's DC term in its flattened
    size x size crop: the centre of the shifted spectrum."""
    return (size // 2) * size + size // 2


def unit_signatures(signatures: np.ndarray) -> np.ndarray:
    """float32 [N, size * size] signatures with the DC term zero and unit-length rows (rows
    that are zero stay zero)."""
    x = np.array(signatures, np.float32)
    size = int(round(x.shape[-1] ** 0.5)) if x.ndim else 0
    if x.ndim != 2 or size * size != x.shape[1]:
        raise ValueError(f"signatures must be [N, size * size], got shape {x.shape}")
    x[:, dc_position(size)] = 0.0
    x /= np.maximum(np.sqrt(np.einsum("ij,ij->i", x, x)), 1e-12)[:, None]
    return x


def compared_signatures(signatures: np.ndarray, norm: str) -> np.ndarray:
    """Joint's signatures as `norm` compares them ('raw': as given)."""
    if norm == "raw":
        return signatures
    if norm == "unit":
        return unit_signatures(signatures)
    raise ValueError(f"unknown joint_signature_norm {norm!r}, expected one of {SIGNATURE_NORMS}")
