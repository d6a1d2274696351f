"""Prepared files from elsewhere: never unpickled, and every array checked before use."""

from __future__ import annotations

import numpy as np
import pytest
from training_util import write_prepared_sessions

from radar2lidar.errors import DatasetError
from radar2lidar.preprocessing.store import load_prepared, prepared_content_digest


@pytest.fixture
def prepared(tmp_path):
    return write_prepared_sessions(tmp_path / "data", frames_per_session=10)[0]


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data.update(changes)
    np.savez(dst, **data)
    return dst


def test_a_valid_file_loads(prepared):
    seq = load_prepared(prepared)
    assert seq.radar_sc.dtype == np.uint8 and len(seq) == 10


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("radar_sc", lambda s: s.radar_sc.astype(np.float64), "radar_sc is float64"),
        ("lidar_sc", lambda s: s.lidar_sc.astype(np.int16), "lidar_sc is int16"),
        ("timestamps", lambda s: s.timestamps.astype(np.float32), "timestamps is float32"),
        ("poses", lambda s: np.where(np.arange(3) == 1, np.nan, s.poses), "NaN"),
        ("poses", lambda s: s.poses[:, :2], "expected \\(10, 3\\)"),
        ("radar_sc", lambda s: s.radar_sc[:, :20], "radar_sc has shape"),
    ],
)
def test_wrong_arrays_are_named(prepared, tmp_path, key, value, message):
    bad = _rewrite(prepared, tmp_path / "bad.npz", **{key: value(load_prepared(prepared))})
    with pytest.raises(DatasetError, match=message) as e:
        load_prepared(bad)
    assert "bad.npz" in str(e.value)


def test_object_arrays_are_never_unpickled(prepared, tmp_path):
    obj = np.array([{"not": "data"}], dtype=object)
    bad = _rewrite(prepared, tmp_path / "bad.npz", name=obj)
    with pytest.raises(DatasetError, match="bad.npz"):
        load_prepared(bad)


def test_the_content_digest_is_read_without_the_images(prepared, tmp_path):
    seq = load_prepared(prepared)
    assert prepared_content_digest(prepared) == seq.content_digest()
    moved = _rewrite(prepared, tmp_path / "moved.npz", poses=seq.poses + 1.0)
    assert prepared_content_digest(moved) != seq.content_digest()
    (tmp_path / "cut.npz").write_bytes(prepared.read_bytes()[:100])
    with pytest.raises(DatasetError, match="cut.npz"):
        prepared_content_digest(tmp_path / "cut.npz")
