"""Published sensor extrinsics, the Navtech azimuth convention and Boreas' Euler angles, in one
place.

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

# Boreas (pyboreas, utils/radar.py): the Navtech CIR204-H had 0.0596 m bins (200.256 m over
# 3360 bins, DATA_REFERENCE.md) until the sensor upgrade at 1632182400 s UTC (2021-09-21), and
# 0.04381 m bins after it. The encoder counts 5600 per turn (azimuth = encoder * pi / 2800).
BOREAS_UPGRADE_US = 1_632_182_400_000_000
BOREAS_RANGE_RESOLUTION_BEFORE = 0.0596
BOREAS_RANGE_RESOLUTION_AFTER = 0.04381
BOREAS_RANGE_BINS_BEFORE = 3360
BOREAS_ENCODER_SIZE = 5600
# pyboreas calib/T_radar_lidar.txt (every sequence ships its own copy in calib/): lidar points
# -> radar frame. The lidar sits 0.21 m below the radar, turned 46.7 degrees to the right.
BOREAS_T_RADAR_LIDAR = np.array(
    [
        [0.6861993198242922, 0.7274135642622281, 0.0, 0.0],
        [0.7274135642622281, -0.6861993198242922, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.21],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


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
# Boreas' radar frame has the same axes as Oxford's (radar_poses.csv: roll = pi, z down).
BOREAS_RADAR_TO_OURS = OXFORD_TO_OURS


def _principal(angle: np.ndarray, axis: int) -> np.ndarray:
    """[N, 3, 3] principal rotation matrices C_axis(angle), UTIAS (Barfoot) form: the frame
    rotates, so C3(y) = [[c, s, 0], [-s, c, 0], [0, 0, 1]]."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((len(c), 3, 3))
    i, j = [k for k in range(3) if k != axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    sign = -1.0 if axis == 1 else 1.0  # C2 carries -sin above the diagonal
    out[:, i, j] = sign * s
    out[:, j, i] = -sign * s
    return out


def boreas_rotation(heading: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """[N, 3, 3] C_enu_sensor from an applanix/*_poses.csv row, as pyboreas' yawPitchRollToRot:
    C1(roll) C2(pitch) C3(heading). Its columns are the sensor's axes in ENU."""
    h, p, r = (np.atleast_1d(np.asarray(v, np.float64)) for v in (heading, pitch, roll))
    return _principal(r, 0) @ _principal(p, 1) @ _principal(h, 2)


def boreas_euler(rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(heading, pitch, roll) of [N, 3, 3] rotations: the inverse of `boreas_rotation`."""
    c = np.asarray(rotation, np.float64)
    roll = np.arctan2(c[:, 1, 2], c[:, 2, 2])
    pitch = np.arctan2(-c[:, 0, 2], np.hypot(c[:, 1, 2], c[:, 2, 2]))
    heading = np.arctan2(c[:, 0, 1], c[:, 0, 0])
    return heading, pitch, roll
