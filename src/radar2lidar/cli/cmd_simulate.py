"""radar2lidar simulate: multi-session radar and lidar drives in the real datasets' layouts."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from radar2lidar.cli.common import (
    ConfigOption,
    PresetOption,
    ProgressOption,
    RayAddressOption,
    RayOption,
    SetOption,
    build_config,
    console,
    fields,
    friendly_errors,
    reflow,
)
from radar2lidar.errors import ConfigError

if TYPE_CHECKING:
    from radar2lidar.config import Radar2LidarConfig, SimulationConfig


@friendly_errors
def simulate_command(
    out: Annotated[
        Path,
        typer.Option("--out", help="Output folder (a PNG with --compare-real and no --map)."),
    ],
    world: Annotated[
        str | None, typer.Option("--world", help="'town' (procedural) or 'map' (needs --map).")
    ] = None,
    sessions: Annotated[
        int | None, typer.Option("--sessions", help="Number of town sessions (days).", min=1)
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Random seed (deterministic).")] = None,
    layout: Annotated[
        str | None,
        typer.Option(
            "--layout",
            help="On-disk layout: 'mulran' (default), 'oxford', 'boreas', or a ROS bag: 'rosbag1' "
            "(.bag) or 'rosbag2' (SQLite .db3; both need the 'ros' extra).",
        ),
    ] = None,
    map_yaml: Annotated[
        Path | None,
        typer.Option(
            "--map", help="Map to drive in (world 'map'): map.yaml or a point cloud.", exists=True
        ),
    ] = None,
    poses: Annotated[
        list[Path] | None,
        typer.Option(
            "--poses", help="Pose files ('x y yaw' per line), one session each.", exists=True
        ),
    ] = None,
    more_poses: Annotated[
        list[Path] | None,
        typer.Argument(
            help="More pose files (so '--poses A.txt B.txt' works).",
            exists=True,
            show_default=False,
        ),
    ] = None,
    max_frames: Annotated[
        int | None, typer.Option("--max-frames", help="Radar frames per session at most.", min=1)
    ] = None,
    stride: Annotated[
        int | None, typer.Option("--stride", help="Use every k-th pose of a pose file.", min=1)
    ] = None,
    compare_real: Annotated[
        Path | None,
        typer.Option(
            "--compare-real",
            help="Real Oxford folder: draw simulated vs real scans.",
            exists=True,
            file_okay=False,
        ),
    ] = None,
    paper_datasets: Annotated[
        bool,
        typer.Option(
            "--paper-datasets",
            help="Write the paper's sessions, one town per place, in OUT/oxford/ and "
            "OUT/mulran/ under the real datasets' sequence names, for `benchmark paper --oxford "
            "OUT/oxford --mulran OUT/mulran`.",
        ),
    ] = False,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
    ray: RayOption = False,
    ray_address: RayAddressOption = None,
) -> None:
    """Simulate multi-session drives with a Navtech-like radar and a spinning lidar.

    Each session is written atomically in the MulRan layout (or Oxford or Boreas with --layout
    oxford|boreas, or as a ROS bag with --layout rosbag1|rosbag2), so the dataset readers read
    it unchanged; out/world.json and out/config.yaml
    record how to reproduce it. Re-running the same command keeps the sessions already finished
    with the same settings, so an interrupted run resumes. Sessions run in parallel, one process
    per core, or as Ray tasks with --ray (a local instance) or --ray-address (a cluster), with
    the same output byte for byte. With --compare-real, simulated and
    real radar scans are drawn side by side, with their intensity statistics. With
    --compare-real, --map and --poses ROUTE as well, the real scans are placed in the map by
    their GPS track (as `benchmark real` does), the route's first 1500 poses are simulated, and
    the cross-modal realism measure compares the real scans, and the radar simulated at their
    own poses under both radar models (original and calibrated), against the same lidar: Scan
    Context distance to the true place, margin to the best wrong place, image mean and 99th
    percentile, and the share of bright radar cells near lidar occupancy (OUT/
    cross_modal_realism.json and .png).

    With --paper-datasets, the paper's sessions (Table 2) are written for `benchmark paper
    --oxford OUT/oxford --mulran OUT/mulran`, named as the real datasets name them:
    OUT/oxford/2019-01-10-11-46-21-radar-oxford-10k (database) and
    OUT/oxford/2019-01-11-12-26-55-radar-oxford-10k (query) in the Oxford layout;
    OUT/mulran/Riverside02 and Riverside01, KAIST02 and KAIST01 in the MulRan layout. Each
    place is a town of its own, driven on two days that share one metric frame.

    [bold]Examples[/]:

        radar2lidar simulate --world town --sessions 2 --seed 0 --out sim/town

        radar2lidar simulate --preset cpu --world town --out sim/demo --layout oxford

        radar2lidar simulate --preset cpu --world town --out sim/boreas --layout boreas

        radar2lidar simulate --preset cpu --world town --out sim/bags --layout rosbag2

        radar2lidar simulate --world town --sessions 8 --out sim/town8 --ray-address auto

        radar2lidar simulate --map maps/kaist/map.yaml --poses A.txt B.txt --stride 2 --out sim/k

        radar2lidar simulate --compare-real real/oxford-radar-partial --out cmp.png

        radar2lidar simulate --paper-datasets --preset cpu --out sim/paper

        radar2lidar simulate --preset cpu --compare-real real/oxford-radar-partial --map
        real/maps/oxford/map.yaml --poses real/maps/oxford/poses_seq01.txt --stride 2 --out xm
    """
    if paper_datasets:
        given = {
            "--world": world,
            "--sessions": sessions,
            "--layout": layout,
            "--map": map_yaml,
            "--poses": poses or more_poses,
            "--stride": stride,
            "--compare-real": compare_real,
            "--ray": ray,
            "--ray-address": ray_address,
        }
        if clash := [option for option, value in given.items() if value]:
            raise ConfigError(
                f"--paper-datasets writes the paper's own sessions (two days of a town per place, "
                f"in each dataset's layout): it takes no {', '.join(clash)}"
            )
        cfg = build_config(preset, config, [*(overrides or []), *fields("simulation", seed=seed)])
        _paper_datasets(out, cfg, max_frames, progress)
        return
    if map_yaml is not None and world is None:
        world = "map"
    sets = fields(
        "simulation",
        world=world,
        sessions=sessions,
        seed=seed,
        layout=layout,
        max_frames=max_frames,
        stride=stride,
    )
    cfg = build_config(preset, config, [*(overrides or []), *sets])
    sim = cfg.simulation
    if compare_real is not None and map_yaml is not None:
        if not poses:
            raise ConfigError("--compare-real with --map needs --poses ROUTE (the database drive)")
        _compare_cross_modal(compare_real, map_yaml, poses[0], out, cfg, progress)
        return
    if compare_real is not None:
        _compare(compare_real, out, sim)
        return
    pose_files = list(poses or []) + list(more_poses or [])
    if sim.world == "map" and map_yaml is None:
        raise ConfigError("--world map needs --map path/to/map.yaml and --poses")
    if pose_files and map_yaml is None:
        raise ConfigError("--poses needs --map (the world the poses are driven in)")
    from radar2lidar.cluster import ray_target
    from radar2lidar.pipelines.report import rich_table
    from radar2lidar.simulation.api import simulate

    target = ray_target(ray, ray_address, None)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    paths = simulate(
        sim, out, map_yaml=map_yaml, pose_files=pose_files, progress=progress, ray=target
    )
    rows = [[p.name, str(p)] for p in paths]
    console.print(rich_table(f"simulated {sim.layout} sessions", ["session", "path"], rows))


def _paper_datasets(
    out: Path, cfg: Radar2LidarConfig, max_frames: int | None, progress: bool
) -> None:
    from radar2lidar.pipelines.report import rich_table
    from radar2lidar.simulation.paper_datasets import simulate_paper_datasets

    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    written = simulate_paper_datasets(out, cfg.simulation, max_frames=max_frames, progress=progress)
    rows = [[place, str(db), str(query)] for place, (db, query) in written.items()]
    console.print(rich_table("simulated paper sessions", ["place", "database", "query"], rows))
    console.print(
        f"run: radar2lidar benchmark paper --oxford {out / 'oxford'} --mulran {out / 'mulran'}"
    )


def _compare(real_dir: Path, out: Path, sim: SimulationConfig) -> None:
    from radar2lidar.datasets.conventions import OXFORD_RANGE_RESOLUTION_SDK
    from radar2lidar.pipelines.report import rich_table
    from radar2lidar.plotting.realism import compare_figure
    from radar2lidar.simulation.realism import (
        REAL_BANDS,
        real_oxford_scans,
        town_scan_sample,
        widened,
    )

    real = real_oxford_scans(real_dir)
    seeds = tuple(range(sim.seed, sim.seed + 4))
    scans, res = town_scan_sample(seeds, 8, sim.radar_sub_rays, sim.radar_model)
    stats = compare_figure(scans, res, real, OXFORD_RANGE_RESOLUTION_SDK, out)
    rows = [
        [
            key,
            f"{stats['simulated'][key]:.3f}",
            f"{stats['real'][key]:.3f}",
            "{:.4f} - {:.4f}".format(*widened(band)),
        ]
        for key, band in REAL_BANDS.items()
    ]
    columns = ["statistic", "simulated", "real", "accepted band"]
    console.print(rich_table("radar intensity / 255 within 80 m", columns, rows))
    console.print(f"wrote {out}")


def _compare_cross_modal(
    real_dir: Path, map_yaml: Path, route: Path, out: Path, cfg: Radar2LidarConfig, progress: bool
) -> None:
    from radar2lidar.io_utils import write_json_atomic
    from radar2lidar.pipelines.real_radar import compare_cross_modal, place_and_render
    from radar2lidar.pipelines.report import rich_table
    from radar2lidar.pipelines.stages import StageTimer
    from radar2lidar.simulation.radar_model import RADAR_CALIBRATIONS

    scene = place_and_render(
        real_dir, map_yaml, route, out, cfg, StageTimer(3, console.print), progress=progress
    )
    res = compare_cross_modal(
        scene.queries, scene.database, real_dir, map_yaml, cfg.simulation, out
    )
    write_json_atomic(out / "cross_modal_realism.json", res)
    models = list(RADAR_CALIBRATIONS)
    rows = [
        [k, f"{v:.3f}", *(f"{res[m]['mean'][k]:.3f}" for m in models)]
        for k, v in res["real"]["mean"].items()
    ]
    title = f"cross-modal realism, means over {res['real']['scans']} scans"
    columns = ["measure", "real", *(f"simulated, {m}" for m in models)]
    console.print(rich_table(title, columns, rows))
    console.print(f"wrote {out / 'cross_modal_realism.json'}, {out / res['figure']}")


def register(app: typer.Typer) -> None:
    app.command("simulate", help=reflow(simulate_command.__doc__))(simulate_command)
