"""radar2lidar info: detect a dataset's layout and print its frame counts, duration and length."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from radar2lidar.cli.common import check_choice, console, friendly_errors, reflow


def _utc(us: int | None) -> str:
    if us is None:
        return "-"
    return datetime.fromtimestamp(us / 1e6, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


def _duration(s: float) -> str:
    h, rem = divmod(int(round(s)), 3600)
    return f"{s:.1f} s ({h}:{rem // 60:02d}:{rem % 60:02d})"


def sequence_table(summary: dict[str, Any]) -> Table:
    table = Table(title=f"{summary['layout']} sequence", show_header=False)
    table.add_column("field", style="bold cyan")
    table.add_column("value")
    table.add_row("layout", str(summary["layout"]))
    table.add_row("path", str(summary["path"]))
    table.add_row("radar frames", str(summary["radar_frames"]))
    table.add_row("lidar frames", str(summary["lidar_frames"]))
    for key, value in summary.items():
        if key.endswith("_frames") and key not in ("radar_frames", "lidar_frames"):
            table.add_row(key.removesuffix("_frames").replace("_", " ") + " frames", str(value))
    table.add_row("duration", _duration(float(summary["duration_s"])))
    km = summary["length_km"]
    table.add_row("driven", "unknown (no usable poses)" if km is None else f"{float(km):.3f} km")
    table.add_row("time span (UTC)", f"{_utc(summary['start_us'])} -> {_utc(summary['end_us'])}")
    if "pose_source" in summary:
        table.add_row("poses from", str(summary["pose_source"]))
    if summary.get("utm_origin") is not None:
        table.add_row("UTM origin subtracted", ", ".join(f"{v:.0f}" for v in summary["utm_origin"]))
    if "pose_problem" in summary:
        table.add_row("poses", f"[red]{summary['pose_problem']}[/]")
    return table


def map_tables(summary: dict[str, Any]) -> list[Table]:
    head = Table(title="map with poses", show_header=False)
    head.add_column("field", style="bold cyan")
    head.add_column("value")
    w, h = summary["map_pixels"]
    mw, mh = summary["map_size_m"]
    head.add_row("layout", "map")
    head.add_row("path", str(summary["path"]))
    head.add_row("map size", f"{w} x {h} px, {mw:.0f} x {mh:.0f} m")
    head.add_row("resolution", f"{summary['resolution_m']} m / px")
    head.add_row("pose files", str(len(summary["sessions"])))
    sessions = Table(title="pose files")
    sessions.add_column("session", style="bold cyan")
    sessions.add_column("file")
    sessions.add_column("frames", justify="right")
    sessions.add_column("km", justify="right")
    for name, s in summary["sessions"].items():
        sessions.add_row(name, f"poses_{name}.txt", str(s["frames"]), f"{s['length_km']:.3f}")
    return [head, sessions]


POSE_SOURCES = ("auto", "ins", "odometry")


def _topic_option(what: str) -> Any:
    return typer.Option(help=f"ROS bags only: the {what} topic, when the bag has several.")


@friendly_errors
def info_command(
    dataset_dir: Annotated[
        Path,
        typer.Argument(
            help="An Oxford Radar RobotCar, MulRan, Boreas or map-with-poses folder, or a ROS bag."
        ),
    ],
    pose_source: Annotated[
        str,
        typer.Option(help="Oxford only: auto (INS if present), ins or odometry."),
    ] = "auto",
    radar_topic: Annotated[str | None, _topic_option("radar sensor_msgs/Image")] = None,
    lidar_topic: Annotated[str | None, _topic_option("lidar sensor_msgs/PointCloud2")] = None,
    pose_topic: Annotated[str | None, _topic_option("Odometry or PoseStamped")] = None,
    gps_topic: Annotated[str | None, _topic_option("sensor_msgs/NavSatFix")] = None,
) -> None:
    """Detect a dataset's layout and print frame counts, duration, driven km and time span.

    [bold]Example[/]:

        radar2lidar info ../shared/real/oxford-radar-partial

        radar2lidar info drive.bag --radar-topic /radar/polar
    """
    from radar2lidar.datasets.base import Sequence
    from radar2lidar.datasets.factory import detect_layout, open_dataset

    check_choice(pose_source, POSE_SOURCES, "--pose-source")
    layout = detect_layout(dataset_dir)
    options: dict[str, Any] = {"pose_source": pose_source} if layout == "oxford" else {}
    if layout in ("rosbag1", "rosbag2"):
        topics = dict(
            radar_topic=radar_topic, lidar_topic=lidar_topic, pose_topic=pose_topic,
            gps_topic=gps_topic,
        )  # fmt: skip
        options = {k: v for k, v in topics.items() if v is not None}
    ds = open_dataset(dataset_dir, **options)
    if isinstance(ds, Sequence):
        tables = [sequence_table(ds.summary_without_poses_if_broken())]
    else:
        tables = map_tables(ds.summary())
    for t in tables:
        console.print(t)


def register(app: typer.Typer) -> None:
    app.command("info", help=reflow(info_command.__doc__))(info_command)
