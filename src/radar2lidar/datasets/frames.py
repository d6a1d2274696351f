"""Iterate over radar frames, skipping unreadable ones only when the user asked for it."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from radar2lidar.datasets.base import RadarScan, Sequence
from radar2lidar.errors import DatasetError


@dataclass(frozen=True)
class Frame:
    index: int  # radar frame index in the sequence
    radar: RadarScan
    lidar: np.ndarray | None  # float32 [M, 4] vehicle frame, when requested and available


@dataclass
class ValidFrames:
    """Iterable of Frame; after (or during) iteration `skipped` lists (index, reason)."""

    seq: Sequence
    indices: list[int]
    skip_bad: bool = True
    with_lidar: bool = False
    skipped: list[tuple[int, str]] = field(default_factory=list)

    @property
    def skipped_count(self) -> int:
        return len(self.skipped)

    def __iter__(self) -> Iterator[Frame]:
        self.skipped.clear()
        want_lidar = self.with_lidar and self.seq.has_lidar
        for i in self.indices:
            try:
                radar = self.seq.radar(i)
                lidar = self.seq.lidar(i) if want_lidar else None
            except DatasetError as e:
                if not self.skip_bad:
                    raise
                self.skipped.append((i, str(e)))
                continue
            yield Frame(i, radar, lidar)


def iter_valid_frames(
    seq: Sequence,
    indices: Iterable[int] | None = None,
    *,
    skip_bad: bool = True,
    with_lidar: bool = False,
) -> ValidFrames:
    """Frames of `seq` (all, or `indices`); bad ones raise, or are skipped and counted.

    >>> frames = iter_valid_frames(seq, skip_bad=True)
    >>> for f in frames: ...
    >>> print(frames.skipped_count)
    """
    idx = list(range(len(seq))) if indices is None else [int(i) for i in indices]
    return ValidFrames(seq, idx, skip_bad=skip_bad, with_lidar=with_lidar)
