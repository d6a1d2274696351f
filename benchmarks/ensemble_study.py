"""The map-built study (`scale_geometry.py`) with several Joint runs joined into one ensemble
(`model.ensemble`, issue 22): for judging members trained apart before a recipe trains them.

    python benchmarks/ensemble_study.py --ensemble runs/a/sim2real,runs/b/sim2real \\
        --bench real_bench --cache geometry_places --distractors 0,10000 --models-only \\
        --out ensemble.json

Every other argument is `scale_geometry.py`'s; its --checkpoint is the joined run, which keeps
the first member's settings (its re-rank length included).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from radar2lidar.model.checkpoint import read_run_config, save_ensemble_checkpoint


def joined_run(members: list[Path], out: Path) -> Path:
    """The members' last weights as one ensemble run in `out`."""
    cfg = read_run_config(members[0])
    model = cfg.model.model_copy(update={"members": len(members)})
    save_ensemble_checkpoint(out, members, cfg.model_copy(update={"model": model}))
    return out


def main() -> None:
    at = sys.argv.index("--ensemble")
    members = [Path(r) for r in sys.argv[at + 1].split(",")]
    del sys.argv[at : at + 2]
    if "--checkpoint" in sys.argv:
        sys.exit("ensemble_study: --checkpoint is the joined run; give --ensemble only")
    sys.path.insert(0, str(Path(__file__).parent))
    import scale_geometry

    with tempfile.TemporaryDirectory(prefix="ensemble_") as tmp:
        sys.argv += ["--checkpoint", str(joined_run(members, Path(tmp)))]
        scale_geometry.main()


if __name__ == "__main__":
    main()
