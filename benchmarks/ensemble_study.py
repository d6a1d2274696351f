"""The map-built study (`scale_geometry.py`) with several Joint runs as one model (issue 22):
the signature is the members' side by side, each scaled by 1/sqrt(M); the embedding is theirs
stacked along the ring axis, so the re-rank's shift search sums the members' correlations at
each shift. For judging an ensemble before it is built into the product.

    python benchmarks/ensemble_study.py --ensemble runs/a/sim2real,runs/b/sim2real \\
        --bench real_bench --cache geometry_places --distractors 0,10000 --models-only \\
        --out ensemble.json

Every other argument is `scale_geometry.py`'s (its --checkpoint is ignored).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import radar2lidar.pipelines.real_radar_scale as real_radar_scale
from radar2lidar.inference.embedder import load_embedder


class Ensemble:
    """The members' descriptors as one Joint model's (the Embedder methods a study uses)."""

    method = "joint"

    def __init__(self, runs: list[Path]):
        self.members = [load_embedder(r) for r in runs]
        self.shape = self.members[0].shape

    def signatures(self, images: np.ndarray, modality: str, batch_size: int = 256) -> np.ndarray:
        return self.embeddings_and_signatures(images, modality, batch_size)[1]

    def embeddings_and_signatures(
        self, images: np.ndarray, modality: str, batch_size: int = 256
    ) -> tuple[np.ndarray, np.ndarray]:
        parts = [m.embeddings_and_signatures(images, modality, batch_size) for m in self.members]
        scale = np.float32(1 / np.sqrt(len(parts)))
        embeddings = np.concatenate([e for e, _ in parts], axis=1)
        return embeddings, np.concatenate([s * scale for _, s in parts], axis=1)


def main() -> None:
    at = sys.argv.index("--ensemble")
    runs = [Path(r) for r in sys.argv[at + 1].split(",")]
    del sys.argv[at : at + 2]
    real_radar_scale.load_embedders = lambda *_: {"joint": Ensemble(runs)}
    sys.path.insert(0, str(Path(__file__).parent))
    import scale_geometry

    scale_geometry.joint_run = lambda *_: runs[0]  # not the shipped model's notice: unused
    scale_geometry.main()


if __name__ == "__main__":
    main()
