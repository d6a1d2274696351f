"""Distributed training on this machine: one process against torchrun with N gloo processes.

Both runs train the same recipe (the cpu preset: width 8, batch 16, batch-hard mining) on the
same synthetic prepared sessions from the same seed, through the real command lines
(`python -m radar2lidar train` and `torchrun --standalone --nproc-per-node N -m radar2lidar
train`), one after the other, plus one process on one thread (what each of the N processes
gets). Reported: the median seconds per step (from metrics.csv, first step left out), images per
second, the whole command's wall time, and how far the distributed run's weights and losses end
from the single process's.

    python benchmarks/bench_distributed.py                       # 2 processes, 20 steps
    python benchmarks/bench_distributed.py --precision bfloat16 --steps 40
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from training_util import write_prepared_sessions  # noqa: E402

from radar2lidar.model.checkpoint import MODEL_FILE, latest_checkpoint  # noqa: E402


def run(cmd: list[str], out: Path) -> tuple[float, list[dict[str, str]]]:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(out / "metrics.csv") as f:
        return wall, list(csv.DictReader(f))


def step_seconds(rows: list[dict[str, str]]) -> float:
    t = [float(r["seconds"]) for r in rows]
    return statistics.median(b - a for a, b in zip(t, t[1:], strict=False))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nproc", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--width", type=int, default=8)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--precision", default="float32", choices=["float32", "bfloat16"])
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    work = Path(tempfile.mkdtemp(prefix="bench_distributed_"))
    data = write_prepared_sessions(work / "data", frames_per_session=300)
    common = [
        "train", "--preset", "cpu", "--no-progress",
        *[a for p in data for a in ("--train", str(p))],
        "--set", f"model.base_channels={args.width}",
        "--set", f"training.batch_size={args.batch}",
        "--set", f"training.triplets_per_epoch={args.batch * args.steps}",
        "--set", "training.epochs=1",
        "--set", f"training.precision={args.precision}",
    ]  # fmt: skip
    one, many, lone = work / "one", work / "many", work / "one_thread"
    threads = max(1, cores // args.nproc)
    single = [sys.executable, "-m", "radar2lidar", *common, "--out", str(one),
              "--set", f"training.num_threads={cores}"]  # fmt: skip
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone",
                "--nproc-per-node", str(args.nproc), "-m", "radar2lidar", *common,
                "--out", str(many), "--set", f"training.num_threads={threads}"]  # fmt: skip
    wall_1, rows_1 = run(single, one)
    wall_n, rows_n = run(torchrun, many)
    one_thread = [*single[: single.index("--out")], "--out", str(lone), "--set",
                  "training.num_threads=1"]  # fmt: skip
    wall_t, rows_t = run(one_thread, lone)
    images = 6 * args.batch  # anchors, positives and negatives, radar and lidar
    s1, sn, st = step_seconds(rows_1), step_seconds(rows_n), step_seconds(rows_t)
    print(f"{cores} cores, width {args.width}, batch {args.batch}, {args.precision}, "
          f"{args.steps} steps")  # fmt: skip
    print(f"1 process x {cores} threads: {s1:.3f} s/step, {images / s1:.0f} images/s, "
          f"command {wall_1:.1f} s")  # fmt: skip
    print(f"{args.nproc} processes x {threads} threads (gloo): {sn:.3f} "
          f"s/step, {images / sn:.0f} images/s, command {wall_n:.1f} s; speed ratio "
          f"{s1 / sn:.2f}")  # fmt: skip
    print(f"1 process x 1 thread: {st:.3f} s/step, {images / st:.0f} images/s, command "
          f"{wall_t:.1f} s; {args.nproc} processes are {st / sn:.2f} times as fast")  # fmt: skip
    w1 = load_file(str(latest_checkpoint(one) / MODEL_FILE))
    wn = load_file(str(latest_checkpoint(many) / MODEL_FILE))
    floats = [k for k in w1 if w1[k].is_floating_point() and "running" not in k]
    dw = max(float((w1[k] - wn[k]).abs().max()) for k in floats)
    loss = [(float(a["loss"]), float(b["loss"])) for a, b in zip(rows_1, rows_n, strict=True)]
    dl = max(abs(a - b) / abs(a) for a, b in loss)
    print(f"after {args.steps} steps: max |weight difference| {dw:.2e} (lr 1e-3 per step), "
          f"max relative loss difference {dl:.2e}")  # fmt: skip


if __name__ == "__main__":
    main()
