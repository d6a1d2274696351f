"""What importing a module drags in, each time in a fresh interpreter.

The light modules (dataset base classes, the factory, the array-level metrics, the CLI entry
point) must not pull in numba, matplotlib or torch: they are slow to import, and the CLI must
start fast. Importing the whole package must leave matplotlib's backend alone. Each check comes
with a control showing that the same probe does see the thing it looks for.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import radar2lidar

HEAVY = ("numba", "matplotlib", "torch")
SRC = Path(radar2lidar.__file__).resolve().parent
BACKEND_SWITCH = re.compile(r"\b(?:matplotlib|mpl)\.use\(|\bswitch_backend\(")


def run_python(code: str, **env: str) -> dict:
    """Run `code` in a fresh interpreter; it prints one JSON object last, which is returned."""
    r = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=300,
    )
    assert r.returncode == 0, f"subprocess failed ({r.returncode}):\n{r.stderr[-4000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


def heavy_after_import(module: str) -> set[str]:
    """Which of HEAVY are in sys.modules after `import module` in a fresh interpreter."""
    out = run_python(
        f"""
        import importlib, json, sys
        importlib.import_module({module!r})
        print(json.dumps({{"loaded": [m for m in {HEAVY!r} if m in sys.modules]}}))
        """
    )
    return set(out["loaded"])


# --- controls: the probe sees a heavy import where there is one, and a broken import -----------


@pytest.mark.parametrize(
    ("module", "heavy"),
    [
        ("radar2lidar.simulation.raycast", "numba"),
        ("radar2lidar.plotting.common", "matplotlib"),
        ("radar2lidar.model.unet", "torch"),
    ],
)
def test_control_probe_sees_heavy_imports(module: str, heavy: str):
    assert heavy in heavy_after_import(module)


def test_control_probe_fails_on_a_module_that_does_not_import():
    with pytest.raises(AssertionError, match="ModuleNotFoundError"):
        heavy_after_import("radar2lidar.no_such_module")


# --- the light modules --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("module", "forbidden"),
    [
        ("radar2lidar.datasets.base", {"numba", "matplotlib", "torch"}),
        ("radar2lidar.datasets.factory", {"numba", "matplotlib"}),
        ("radar2lidar.evaluation.metrics", {"matplotlib", "torch"}),
        ("radar2lidar.evaluation.precision_recall", {"matplotlib", "torch"}),
        ("radar2lidar.cli.main", {"numba", "matplotlib", "torch"}),
    ],
)
def test_light_module_loads_no_heavy_package(module: str, forbidden: set[str]):
    assert heavy_after_import(module) & forbidden == set()


# --- matplotlib's backend -----------------------------------------------------------------------

IMPORT_ALL = """
    import importlib, json, pkgutil
    import matplotlib
    import radar2lidar

    before = matplotlib.get_backend()
    failed = []
    for info in pkgutil.walk_packages(radar2lidar.__path__, "radar2lidar.", onerror=failed.append):
        try:
            importlib.import_module(info.name)
        except Exception as e:
            failed.append(f"{info.name}: {type(e).__name__}: {e}")
    EXTRA
    print(json.dumps({"before": before, "after": matplotlib.get_backend(), "failed": failed}))
"""


def backend_around_import_all(extra: str = "pass") -> dict:
    return run_python(IMPORT_ALL.replace("EXTRA", extra), MPLBACKEND="svg")


def test_importing_every_module_leaves_the_matplotlib_backend_alone():
    out = backend_around_import_all()
    assert out["before"] == "svg"
    assert out["failed"] == []
    assert out["after"] == "svg"


def test_control_backend_check_sees_a_switch():
    out = backend_around_import_all('matplotlib.use("agg")')
    assert out["before"] == "svg" and out["after"] == "agg"


def files_switching_backend(root: Path) -> list[str]:
    return sorted(
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if BACKEND_SWITCH.search(p.read_text(encoding="utf-8"))
    )


def test_no_source_file_switches_the_matplotlib_backend():
    assert len(list(SRC.rglob("*.py"))) > 50  # the scan does see the package's sources
    assert files_switching_backend(SRC) == []


def test_control_backend_switch_scan_finds_one(tmp_path: Path):
    (tmp_path / "a.py").write_text("import matplotlib\n\nmatplotlib.use('Agg')\n")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "b.py").write_text("import matplotlib as mpl\nmpl.use('Agg')\n")
    (tmp_path / "c.py").write_text("import matplotlib.pyplot as plt\nplt.switch_backend('svg')\n")
    (tmp_path / "d.py").write_text("# uses matplotlib, never switches its backend\n")
    assert files_switching_backend(tmp_path) == ["a.py", "c.py", str(Path("pkg", "b.py"))]
