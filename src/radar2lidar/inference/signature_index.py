"""A signature bank's retrieval index, built once and kept next to the bank.

The bank's vectors are memory-mapped, never loaded: straight from an `.npy`, or from the stored
(uncompressed, as `save_signatures` writes it) member of a signature-bank `.npz`. The index
chosen for the bank's size (`evaluation.ann.plan_index`) is saved beside it as
`<bank>.<key>.<digest>.faiss`, the digest covering the vectors' content, the plan and the FAISS
version, so a changed bank or plan builds a new one and replaces the stale file.
"""

from __future__ import annotations

import dataclasses
import json
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from radar2lidar.errors import DatasetError
from radar2lidar.evaluation.ann import (
    IndexPlan,
    ann_search,
    build_index,
    plan_index,
    set_search_params,
)
from radar2lidar.fingerprint import array_digest
from radar2lidar.io_utils import atomic_path

_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


def _npz_member(path: Path, key: str) -> np.ndarray:
    """The array `key` of an uncompressed .npz, memory-mapped in place (np.load cannot)."""
    try:
        with zipfile.ZipFile(path) as z:
            info = z.getinfo(f"{key}.npy")
            if info.compress_type != zipfile.ZIP_STORED:
                raise DatasetError(path, f"{key} is compressed; save the bank uncompressed")
            with open(path, "rb") as f:
                f.seek(info.header_offset)
                local = f.read(30)
                if local[:4] != b"PK\x03\x04":
                    raise DatasetError(path, f"{key}: bad zip local header")
                name_len = int.from_bytes(local[26:28], "little")
                extra_len = int.from_bytes(local[28:30], "little")
                f.seek(info.header_offset + 30 + name_len + extra_len)
                read_header = _HEADER_READERS.get(np.lib.format.read_magic(f))
                if read_header is None:
                    raise DatasetError(path, f"{key}: unsupported .npy format version")
                shape, fortran, dtype = read_header(f)
                offset = f.tell()
    except KeyError:
        raise DatasetError(path, f"not a signature bank: no {key!r} array") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise DatasetError(path, f"not a readable signature bank ({e})") from e
    if dtype.hasobject:
        raise DatasetError(path, f"{key} holds Python objects")
    order = "F" if fortran else "C"
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order=order)


def signature_vectors(path: Path, key: str = "lidar") -> np.ndarray:
    """The [N, D] float32 signatures of a bank, memory-mapped: an .npy, or `key` of an .npz."""
    path = Path(path)
    if path.suffix == ".npy":
        try:
            vectors = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise DatasetError(path, f"not a readable .npy of signatures ({e})") from e
    else:
        vectors = _npz_member(path, key)
    if vectors.ndim != 2 or vectors.dtype != np.float32 or not vectors.flags.c_contiguous:
        raise DatasetError(
            path, f"signatures are {vectors.dtype} {list(vectors.shape)}, expected float32 [N, D]"
        )
    if len(vectors) == 0:
        raise DatasetError(path, "the signature bank is empty")
    return vectors


@dataclasses.dataclass
class BankIndex:
    """A bank's memory-mapped vectors with the index chosen for them, ready to search."""

    vectors: np.ndarray
    plan: IndexPlan
    index: object  # a FAISS index, or None for exact search
    path: Path | None  # the saved index file (None for exact search)
    built: bool  # True when this call built it, False when it was read from `path`
    build_s: float  # seconds building (or reading) the index

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(Euclidean distances [Q, k], place indices [Q, k]) of the k nearest places."""
        return ann_search(self.vectors, self.index, self.plan, queries, k)


def index_digest(vectors: np.ndarray, plan: IndexPlan) -> str:
    import faiss

    settings = json.dumps(dataclasses.asdict(plan.built_by()), sort_keys=True)
    settings += plan.factory(vectors.shape[1])
    return array_digest(vectors, extra=settings + faiss.__version__)


def _read(path: Path, n: int, dim: int, log: Callable[[str], None] | None):
    """The saved index at `path` if it is readable and holds `n` places of `dim`, else None."""
    import faiss

    try:
        index = faiss.read_index(str(path))
    except RuntimeError as e:
        if log:
            log(f"rebuilding {path.name}: unreadable ({str(e).splitlines()[0]})")
        return None
    if index.ntotal != n or index.d != dim:
        if log:
            log(f"rebuilding {path.name}: it holds {index.ntotal} x {index.d}, not {n} x {dim}")
        return None
    return index


def open_bank_index(
    bank: Path, key: str = "lidar", log: Callable[[str], None] | None = None, **overrides
) -> BankIndex:
    """The index of `bank`'s `key` signatures: read from beside the bank when its digest
    matches, else built (settings: `plan_index`, each overridable by name) and saved there."""
    import faiss

    bank = Path(bank)
    vectors = signature_vectors(bank, key)
    plan = plan_index(*vectors.shape, **overrides)
    if plan.kind == "flat":
        return BankIndex(vectors, plan, None, None, False, 0.0)
    start = time.perf_counter()
    path = bank.with_name(f"{bank.stem}.{key}.{index_digest(vectors, plan)}.faiss")
    index = _read(path, *vectors.shape, log) if path.is_file() else None
    built = index is None
    if built:
        index = build_index(vectors, plan, log)
        with atomic_path(path) as tmp:
            faiss.write_index(index, str(tmp))
        for stale in bank.parent.glob(f"{bank.stem}.{key}.*.faiss"):
            if stale != path:
                stale.unlink(missing_ok=True)
    set_search_params(index, plan)
    return BankIndex(vectors, plan, index, path, built, time.perf_counter() - start)
