"""The sim-to-real transfer of a learned descriptor, read from the real scans and their twins.

A twin is radar simulated at its real scan's own pose in the map's world. If the network saw
real radar as it sees simulated radar, a real scan's descriptor would lie next to its twin's and
retrieve what its twin retrieves. How far the two lie apart, against how far the real scan lies
from the nearest wrong place, says whether wrong places draw real radar because of the transfer
or because they are simply close.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from radar2lidar.evaluation.metrics import true_place_rank
from radar2lidar.localization.matching import correlate, unit_spectra


def correlation_distances(query: np.ndarray, database: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """[Q, M] 1 - the best normalised circular cross-correlation over every sector shift, of
    each query embedding [Q, R, S] with every database embedding [M, R, S]."""
    sectors = query.shape[2]
    return np.concatenate(
        [
            correlate(query, unit_spectra(database[s : s + chunk]), sectors)[0]
            for s in range(0, len(database), chunk)
        ],
        axis=1,
    )


def _nearest(dist: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Each row's smallest distance where `mask` holds (NaN where it never does)."""
    out = np.where(mask, dist, np.inf).min(axis=1)
    return np.where(np.isfinite(out), out, np.nan)


def transfer_measure(
    real: dict[str, np.ndarray],
    twin: dict[str, np.ndarray],
    database: dict[str, np.ndarray],
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    distance: float,
) -> dict[str, list[float]]:
    """Per real scan, for the signatures (`signature` [N, D]) and the embeddings (`embedding`
    [N, R, S]) of the real scans, their twins and the database: the rank of the true place (the
    first frame within `distance` m) for the twin, the real scan's rank of the twin's top-1, and
    the real scan's distance to its twin, to the true place and to the nearest wrong place."""
    true = np.linalg.norm(query_poses[:, None, :2] - db_poses[None, :, :2], axis=2) <= distance
    out: dict[str, list[float]] = {}
    for kind in ("signature", "embedding"):
        if kind == "signature":
            to_db, twin_to_db = cdist(real[kind], database[kind]), cdist(twin[kind], database[kind])
            to_twin = np.linalg.norm(real[kind] - twin[kind], axis=1)
        else:
            to_db = correlation_distances(real[kind], database[kind])
            twin_to_db = correlation_distances(twin[kind], database[kind])
            to_twin = np.diag(correlation_distances(real[kind], twin[kind]))
        real_order = np.argsort(to_db, axis=1, kind="stable")
        twin_order = np.argsort(twin_to_db, axis=1, kind="stable")
        twin_top1 = twin_order[:, 0]
        rank_of_twin_top1 = (real_order == twin_top1[:, None]).argmax(axis=1) + 1
        out |= {
            f"{kind}_twin_true_rank": true_place_rank(
                twin_order, query_poses, db_poses, distance
            ).tolist(),
            f"{kind}_real_rank_of_twin_top1": rank_of_twin_top1.astype(float).tolist(),
            f"{kind}_to_twin": to_twin.tolist(),
            f"{kind}_to_true_place": _nearest(to_db, true).tolist(),
            f"{kind}_to_nearest_wrong_place": _nearest(to_db, ~true).tolist(),
        }
    return out


def bank_transfer(bank, distance: float, real: str = "real") -> dict[str, list[float]]:
    """`transfer_measure` of Joint from a DescriptorBank holding the real scans (session
    `real`), their twins ('twin') and the lidar 'database'."""
    views = [
        {
            "signature": bank.get("joint", session, modality),
            "embedding": bank.embeddings("joint", session, modality),
        }
        for session, modality in ((real, "radar"), ("twin", "radar"), ("database", "lidar"))
    ]
    poses = (bank.sessions[real].poses, bank.sessions["database"].poses)
    return transfer_measure(*views, *poses, distance)
