"""radar2lidar align: place a drive in a map's frame by fitting its GPS track to a route."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import console, friendly_errors, reflow


@friendly_errors
def align_command(
    track: Annotated[
        Path,
        typer.Option("--track", help="GPS/INS CSV with timestamp, northing, easting.", exists=True),
    ],
    to: Annotated[
        Path, typer.Option("--to", help="Reference poses ('x y yaw' per line) in the map frame.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("alignment"),
    max_km: Annotated[
        float, typer.Option("--max-km", help="Fit on the track's first KM only.")
    ] = 3.0,
) -> None:
    """Fit the rigid transform (rotation and translation, no scale) that lays a drive's UTM
    track onto a reference trajectory of the same route, by ICP from many starts.

    Writes OUT/alignment.json (transform, residuals) and OUT/track_in_map.txt (timestamp_us
    x y yaw of every fix in the map frame). The track is read as x = northing, y = -easting.

    [bold]Example[/]:

        radar2lidar align --track drive/gps/gps.csv --to maps/oxford/poses_seq01.txt --out al
    """
    import numpy as np

    from radar2lidar.alignment import poses_along_track
    from radar2lidar.datasets.gps import fit_track, read_utm_track
    from radar2lidar.datasets.occupancy_map import load_pose_file
    from radar2lidar.geometry import transform_points
    from radar2lidar.io_utils import atomic_path, write_json_atomic
    from radar2lidar.pipelines.report import rich_table

    t, xy = read_utm_track(track)
    fit = fit_track(track, xy, load_pose_file(to), max_length=1000.0 * max_km)
    in_map = poses_along_track(t, t, transform_points(fit.transform, xy))
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "alignment.json", {"track": str(track), "to": str(to), **fit.summary()})
    with atomic_path(out / "track_in_map.txt") as tmp:
        np.savetxt(
            tmp,
            np.column_stack([t, in_map]),
            fmt=["%d", "%.3f", "%.3f", "%.6f"],
            header="timestamp_us x y yaw (map frame)",
        )
    x, y, yaw = fit.transform
    columns = ["x (m)", "y (m)", "yaw (deg)", "median residual (m)", "p90 (m)", "inliers"]
    row = [
        f"{x:.2f}",
        f"{y:.2f}",
        f"{np.degrees(yaw):.3f}",
        f"{fit.median_residual_m:.2f}",
        f"{fit.p90_residual_m:.2f}",
        f"{100 * fit.inlier_share:.0f} %",
    ]
    console.print(rich_table(f"{track.name} onto {to.name}", columns, [row]))
    console.print(f"wrote {out / 'alignment.json'} and {out / 'track_in_map.txt'}")


def register(app: typer.Typer) -> None:
    app.command("align", help=reflow(align_command.__doc__))(align_command)
