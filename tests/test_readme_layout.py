"""The README's layout section lists every package of the source tree, and nothing else."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_layout_matches_the_packages():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"^- `(\w+)/`", section, flags=re.M))
    src = ROOT / "src" / "radar2lidar"
    packages = {p.parent.name for p in src.glob("*/__init__.py")}
    assert listed == packages
    modules = {p.stem for p in src.glob("*.py")} - {"__init__"}
    for name in modules:
        assert f"`{name}`" in section, f"top-level module {name} is not in the README layout"
