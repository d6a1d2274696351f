"""Errors that name the offending file, so users can fix their data instead of debugging ours."""

from __future__ import annotations

from pathlib import Path


class Radar2LidarError(Exception):
    """Base class for every error radar2lidar raises on purpose."""


class DatasetError(Radar2LidarError):
    """Bad or unreadable input data: always says which file and what is wrong with it."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(Radar2LidarError):
    """An invalid configuration file, preset or override."""


class OutputInUseError(Radar2LidarError):
    """Another process is writing the same output right now."""

    def __init__(self, path: str | Path, pid: str):
        self.path = Path(path)
        super().__init__(
            f"{self.path}: in use by PID {pid or '?'}, which is writing it now; wait for it to "
            "finish, or choose another output"
        )


class MissingExtraError(Radar2LidarError):
    """An optional feature whose extra is not installed; says which `pip install` adds it."""

    def __init__(self, feature: str, module: str, extra: str):
        super().__init__(
            f"{feature} needs {module}, which is not installed: "
            f"pip install 'radar2lidar[{extra}]' (or pip install -e '.[{extra}]' in a checkout)"
        )
