"""Ray glue shared by `prepare --ray` and `simulate --ray`: start or join a cluster, run a
list of calls as Ray tasks, hand each result back to the driver as it finishes, and draw the
tasks' progress bars on the driver.

Ray is the optional `cluster` extra; this module imports it only when asked to, so the
default install and `--help` never need it.
"""

from __future__ import annotations

import contextlib
import logging
import re
import time
from collections.abc import Callable, Iterable, Iterator
from types import ModuleType
from typing import Any, TypeVar

from tqdm import tqdm

from radar2lidar.errors import ConfigError, MissingExtraError

T = TypeVar("T")
RayTarget = tuple[str | None, int | None]  # (cluster address or None: local, local CPUs)
# What ray.init accepts as a cluster address: "auto", "local", ray://host:port or host:port.
_ADDRESS = re.compile(r"(auto|local|ray://\S+|[\w.\-\[\]:]+:\d+)")


def import_ray(feature: str = "--ray") -> ModuleType:
    """The `ray` module, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise MissingExtraError(feature, "Ray", "cluster") from None
    return ray


def check_address(address: str) -> str:
    """`address` if it reads as a Ray address; a path here is a mistyped command line."""
    if not _ADDRESS.fullmatch(address):
        raise ConfigError(
            f"--ray-address {address!r}: not a Ray address (auto, local, HOST:PORT or "
            "ray://HOST:PORT)"
        )
    return address


def ray_target(use_ray: bool, address: str | None, workers: int | None) -> RayTarget | None:
    """(cluster address, local CPUs) from `--ray`, `--ray-address` and `--workers`, or None
    when neither Ray option is given. Fails at once, before any work, when Ray is missing."""
    if address is None and not use_ray:
        return None
    if address is not None and workers is not None:
        raise ConfigError(
            "--workers sizes a local Ray instance; the cluster at --ray-address runs as many "
            "tasks as it has CPUs"
        )
    import_ray()
    return (None if address is None else check_address(address)), workers


@contextlib.contextmanager
def ray_session(address: str | None = None, cpus: int | None = None) -> Iterator[ModuleType]:
    """Ray, connected for the block: a fresh local instance with `cpus` CPUs (None: every
    core) when `address` is None, else the running cluster at `address` (its own CPUs).

    A caller that already ran `ray.init` keeps its session (it is neither replaced nor shut
    down). Ray's own INFO logs are silenced; workers' output (warnings) still reaches this
    terminal, prefixed by Ray, as a process pool's does.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
    if address is None:  # "local": a new instance even where a cluster runs (None would join)
        options.update(address="local", num_cpus=cpus)
    else:
        options["address"] = check_address(address)
    ray.init(**options)
    try:
        yield ray
    finally:
        ray.shutdown()


class _Tally:
    """A Ray actor holding the latest state of each task's progress bar, for the driver."""

    def __init__(self) -> None:
        self.states: dict[str, dict] = {}

    def put(self, key: str, state: dict) -> None:
        self.states[key] = state

    def read(self) -> dict[str, dict]:
        return self.states


class TaskBar:
    """A tqdm-like bar inside a Ray task (whose stderr is not the user's terminal): it counts
    locally and sends its count to the driver's tally at most every `every` seconds, and on
    close, waiting then, so the driver's final view of every bar is complete."""

    def __init__(
        self,
        tally: Any,
        *,
        total: int,
        desc: str,
        unit: str = "it",
        position: int = 0,
        every: float = 0.5,
    ) -> None:
        self.tally, self.every, self.sent = tally, every, 0.0
        self.state = {"total": total, "unit": unit, "position": position, "n": 0, "closed": False}
        self.key = desc

    def update(self, n: int = 1) -> None:
        self.state["n"] += n
        if time.monotonic() - self.sent >= self.every:
            self._send()

    def close(self) -> None:
        self.state["closed"] = True
        import ray

        ray.get(self._send())

    def _send(self) -> Any:
        self.sent = time.monotonic()
        return self.tally.put.remote(self.key, dict(self.state))


def _draw(ray: ModuleType, tally: Any, bars: dict[str, tqdm]) -> None:
    """Bring the driver's tqdm bars up to the tally's counts."""
    for key, st in ray.get(tally.read.remote()).items():
        if key not in bars:
            bars[key] = tqdm(total=st["total"], desc=key, unit=st["unit"], position=st["position"])
        bar = bars[key]
        if not bar.disable:
            bar.update(st["n"] - bar.n)
            if st["closed"]:
                bar.close()


def run_tasks(
    ray: ModuleType,
    fn: Callable[..., T],
    calls: Iterable[tuple],
    on_done: Callable[[int, T], object] | None = None,
    *,
    bars: bool = False,
) -> list[T]:
    """Run `fn(*args)` for every `args` in `calls` as a one-CPU Ray task, submitted in order
    (Ray starts them first come, first served). Each result goes, as its task finishes, to
    `on_done(k, result)` on the driver for call k, and is then dropped (so nothing piles up in
    memory or the object store); without `on_done` the results are returned in call order.
    The first failure cancels the unfinished tasks and is raised.

    With `bars`, each task gets one more argument, a tally for its `TaskBar`s, and the driver
    draws those bars as the tasks run. `fn` must be a module-level function (workers import
    it by name) whose results pickle.
    """
    remote = ray.remote(num_cpus=1)(fn)
    tally = ray.remote(num_cpus=0)(_Tally).remote() if bars else None
    extra = (tally,) if bars else ()
    pending = {remote.remote(*args, *extra): k for k, args in enumerate(calls)}
    results: list[Any] = [None] * len(pending)
    drawn: dict[str, tqdm] = {}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5 if bars else None)
            if tally is not None:
                _draw(ray, tally, drawn)
            if not ready:
                continue
            k = pending.pop(ready[0])
            result = ray.get(ready.pop())
            if on_done is None:
                results[k] = result
            else:
                on_done(k, result)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        for bar in drawn.values():
            bar.close()
    return results
