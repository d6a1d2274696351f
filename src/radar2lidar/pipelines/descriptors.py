"""From prepared files and trained runs to each method's descriptors, computed once."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.config import ModelConfig
from radar2lidar.errors import DatasetError
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared
from radar2lidar.vocabulary import (
    METHODS,
    TASKS,
    TRAINING_METHODS,
    signature_method,
    training_run,
)


def load_sessions(database: Path, query: Path) -> tuple[PreparedSequence, PreparedSequence]:
    """Both prepared sessions, checked to share one polar grid (else retrieval is meaningless)."""
    db, q = load_prepared(database), load_prepared(query)
    if db.radar_sc.shape[1:] != q.radar_sc.shape[1:]:
        raise DatasetError(
            query,
            f"polar grid {q.radar_sc.shape[1:]} differs from the database's "
            f"{db.radar_sc.shape[1:]} ({database})",
        )
    if len(db) == 0 or len(q) == 0:
        raise DatasetError(database if len(db) == 0 else query, "holds no frames")
    return db, q


def settings_warnings(db: PreparedSequence, q: PreparedSequence) -> list[str]:
    """Representation settings that differ between the sessions (allowed, rarely intended)."""
    a, b = db.config.model_dump(), q.config.model_dump()
    return [
        f"representation.{k} differs: database {a[k]!r}, query {b[k]!r}" for k in a if a[k] != b[k]
    ]


def model_settings(embedder: Any) -> ModelConfig | None:
    """The model settings of the run an embedder was loaded from (None: built in code)."""
    config = getattr(embedder, "config", None)
    return None if config is None else config.model


def load_embedders(
    runs: Mapping[str, Path | None], grid: tuple[int, int] | None = None
) -> dict[str, Any]:
    """Trained runs keyed by training method ('joint', 'disco-radar', ...), each checked to be of
    that method and, when `grid` (rings, sectors) is given, to have been trained on that size."""
    from radar2lidar.inference.embedder import load_embedder  # lazy: pulls in torch models

    out = {}
    for role, run in runs.items():
        if role not in TRAINING_METHODS:
            raise ValueError(f"unknown training method {role!r}; choose from {TRAINING_METHODS}")
        if run is None:
            continue
        emb = load_embedder(Path(run))
        if emb.method != role:
            raise DatasetError(run, f"is a {emb.method!r} run, but was given as the {role} model")
        if grid is not None and emb.shape != tuple(grid):
            raise DatasetError(
                run, f"was trained on {emb.shape} polar images, the sessions hold {tuple(grid)}"
            )
        out[role] = emb
    return out


class DescriptorBank:
    """Each method's descriptors per (session, modality), computed once and reused."""

    def __init__(
        self,
        sessions: Mapping[str, PreparedSequence],
        embedders: Mapping[str, Any],
        log: Callable[[str], None] = lambda s: None,
    ):
        self.sessions, self.embedders, self.log = sessions, embedders, log
        self._cache: dict[tuple[str, str, str], np.ndarray] = {}

    def embedder(self, method: str, modality: str) -> Any | None:
        run = training_run(method, modality)
        return None if run is None else self.embedders.get(run)

    def can_run(self, method: str, task: str) -> bool:
        return all(
            training_run(method, m) is None or self.embedder(method, m) is not None
            for m in TASKS[task]
        )

    def get(self, method: str, session: str, modality: str) -> np.ndarray:
        """The descriptors `method` retrieves with: scan contexts or signatures."""
        method = signature_method(method)
        key = (method, session, modality)
        if key not in self._cache:
            seq = self.sessions[session]
            emb = self.embedder(method, modality)
            if emb is None:
                # Scan Context: uint8 as stored; the cosine ignores scale, chunks convert
                self._cache[key] = seq.radar_sc if modality == "radar" else seq.lidar_sc
            elif method == "joint":  # its re-rankings need the embeddings: one pass for both
                self._joint_pass(session, modality)
            else:
                self.log(f"{METHODS[method]} signatures of the {session} {modality} frames")
                self._cache[key] = emb.signatures(seq.images(modality), modality)
        return self._cache[key]

    def _joint_pass(self, session: str, modality: str) -> None:
        """Joint's signatures and embeddings of a session, from one forward pass."""
        self.log(f"Joint signatures and embeddings of the {session} {modality} frames")
        images = self.sessions[session].images(modality)
        emb, sig = self.embedder("joint", modality).embeddings_and_signatures(images, modality)
        self._cache[("joint", session, modality)] = sig
        self._cache[("joint embeddings", session, modality)] = emb

    def embeddings(self, method: str, session: str, modality: str) -> np.ndarray:
        """The learned [N, R, S] embeddings a re-ranking method compares by shift search (one
        set per network: both re-ranking methods share Joint's)."""
        key = (f"{signature_method(method)} embeddings", session, modality)
        if key not in self._cache:
            self._joint_pass(session, modality)
        return self._cache[key]

    def coarse_index(self, method: str, session: str, modality: str) -> Any:
        """The embeddings' coarse index that Joint + exhaustive re-rank searches first."""
        from radar2lidar.evaluation.exhaustive_rerank import coarse_index

        key = (f"{signature_method(method)} coarse index", session, modality)
        if key not in self._cache:
            self._cache[key] = coarse_index(self.embeddings(method, session, modality))
        return self._cache[key]

    def place_scales(
        self, method: str, session: str, modality: str, neighbours: int
    ) -> list[np.ndarray]:
        """Each place's neighbourhood scale for the signature shortlist (`evaluation.density`),
        one array per member: learned from the whole session, so `head` builds them anew."""
        from radar2lidar.evaluation.density import place_scales
        from radar2lidar.evaluation.member_shortlist import member_columns

        key = (f"{signature_method(method)} scales {neighbours}", session, modality)
        if key not in self._cache:
            poses, members = self.sessions[session].poses, self.embedder(method, modality).members
            self._cache[key] = tuple(  # not an array: `head` does not slice it
                place_scales(sig, poses, neighbours)
                for sig in member_columns(self.get(method, session, modality), members)
            )
        return list(self._cache[key])

    def head(self, session: str, n: int) -> DescriptorBank:
        """A bank whose `session` is that session's first `n` frames, sharing every per-frame
        descriptor computed so far (a database grown by appended places is embedded once)."""
        sessions = dict(self.sessions)
        sessions[session] = sessions[session].select(np.arange(n), sessions[session].name)
        bank = DescriptorBank(sessions, self.embedders, self.log)
        # descriptors per frame are sliced; an index learned from the frames is built anew
        bank._cache = {
            k: v[:n] if k[1] == session else v
            for k, v in self._cache.items()
            if k[1] != session or isinstance(v, np.ndarray)
        }
        return bank
