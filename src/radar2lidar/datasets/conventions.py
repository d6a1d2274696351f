"""Published sensor extrinsics and the Navtech azimuth convention, in one place.

Readers apply these when loading; the simulator applies their inverse when writing, so simulated
drives exercise exactly the same conversion code as real ones.

Extrinsics are (x, y, z, roll, pitch, yaw) of the sensor in the dataset's own vehicle frame.
"""

from __future__ import annotations

import numpy as np

# Oxford Radar RobotCar SDK, extrinsics/*.txt: relative to the vehicle (stereo) frame, which is
# x forward, y right, z down.
OXFORD_RADAR = (-0.71813, 0.12, -0.54479, 0.0, 0.05, 0.0)
OXFORD_VELODYNE_LEFT = (-0.60072, -0.34077, -0.26837, -0.0053948, -0.041998, -3.1337)
OXFORD_VELODYNE_RIGHT = (-0.61153, 0.55676, -0.27023, 0.0027052, -0.041999, -3.1357)
# extrinsics/ins.txt of the RobotCar SDK (INS relative to the same vehicle frame), used to turn
# INS poses into vehicle poses. Quoted from the SDK as distributed; not found in our search index.
OXFORD_INS = (-1.7132, 0.1181, 1.1948, -0.0125, 0.0400, 0.0050)
OXFORD_RANGE_RESOLUTION_SDK = 0.0432  # metres per bin, as the official SDK uses
OXFORD_RANGE_RESOLUTION_DOC = 0.0438  # as the dataset's documentation states
OXFORD_ENCODER_SIZE = 5600
NAVTECH_SWEEP_US = 250_000  # one turn of the Navtech CTS350-X at 4 Hz

# MulRan calibration: base frame x forward, y left, z up.
MULRAN_RADAR = (1.50, -0.04, 1.97, 0.0, 0.0, np.deg2rad(0.9))
MULRAN_OUSTER = (
    1.7042,
    -0.021,
    1.8047,
    np.deg2rad(0.0001),
    np.deg2rad(0.0003),
    np.deg2rad(179.6654),
)
MULRAN_RANGE_RESOLUTION = 0.0595
MULRAN_RANGE_BINS = 3360
NAVTECH_AZIMUTHS = 400


def navtech_bearings(encoder: np.ndarray, encoder_size: int = OXFORD_ENCODER_SIZE) -> np.ndarray:
    """Encoder counts -> bearings CCW from the radar's +x (radians).

    The Navtech head spins clockwise seen from above and counts clockwise from forward, so the
    counter-clockwise bearing is the negated encoder angle.
    """
    return -(np.asarray(encoder, np.float64) / encoder_size) * 2.0 * np.pi


def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the convention of both datasets' extrinsics."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def transform_matrix(extrinsics: tuple[float, ...]) -> np.ndarray:
    """(x, y, z, roll, pitch, yaw) -> 4x4 matrix mapping sensor points into the parent frame."""
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(*extrinsics[3:])
    m[:3, 3] = extrinsics[:3]
    return m


# Oxford's frame (x forward, y right, z down) -> ours (x forward, y left, z up).
OXFORD_TO_OURS = np.diag([1.0, -1.0, -1.0, 1.0])
