"""Model speed: inference signatures/s vs the machine's float32 GEMM peak, and training images/s.

Every figure is measured in the same run as its reference (the GEMM peak, or the baseline
inference mode), so ratios stay meaningful on a shared, noisy machine.

    python benchmarks/bench_model.py                # everything (about 6 minutes on 2 cores)
    python benchmarks/bench_model.py --quick        # 3 rounds, no paper-preset training
    python benchmarks/bench_model.py --widths 64 --profile   # where the width-64 time goes
    python benchmarks/bench_model.py --compile      # also try torch.compile
    python benchmarks/bench_model.py --training-only --quick   # training images/s only
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import torch

from radar2lidar.config import load_config
from radar2lidar.device import autocast, pick_device
from radar2lidar.model import unet
from radar2lidar.model.fusion import fold_batchnorm
from radar2lidar.model.losses import batch_hard_joint_loss
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.signature import fft_signature
from radar2lidar.model.unet import UNet, conv_flops_per_image

CPU = torch.device("cpu")


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def best_time(
    fn: Callable[[], object], repeats: int, warmup: int = 1, device: torch.device = CPU
) -> float:
    """Best wall time of `repeats` calls (the least disturbed by other processes)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return min(times)


def gemm_rate(device: torch.device, n: int = 2048, repeats: int = 3) -> float:
    """float32 FLOP/s of an n^3 matmul, best of `repeats`: the machine's practical peak now."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    return 2 * n**3 / best_time(lambda: a @ b, repeats, device=device)


def inference_modes(width: int, batch: int, device: torch.device, compile_: bool):
    """(mode name, callable computing one batch of signatures) for the variants we tried."""
    torch.manual_seed(0)
    net = UNet(width).to(device).eval()
    x = torch.rand(batch, 1, 40, 120, device=device)

    def run(model: torch.nn.Module, inp: torch.Tensor, ctx) -> Callable[[], object]:
        def f():
            with ctx():
                return fft_signature(model(inp))

        return f

    net_cl = copy.deepcopy(net).to(memory_format=torch.channels_last)
    x_cl = x.contiguous(memory_format=torch.channels_last)
    folded = fold_batchnorm(net_cl).requires_grad_(False)
    modes = [
        ("no_grad", run(net, x, torch.no_grad)),
        ("inference_mode", run(net, x, torch.inference_mode)),
        ("inference_mode+channels_last", run(net_cl, x_cl, torch.inference_mode)),
        # grad mode on (nothing requires grad, so no graph): the convs wrap by a padded copy,
        # as in training, instead of the inference path's edge correction
        ("+folded_batchnorm, padded-copy wrap", run(folded, x_cl, torch.enable_grad)),
        # what Embedder runs: BatchNorm folded into the convolutions, edge-corrected wrap
        ("+folded_batchnorm (embedder)", run(folded, x_cl, torch.inference_mode)),
    ]
    if compile_:
        modes.append(("inference_mode+compile", run(torch.compile(net), x, torch.inference_mode)))
        compiled = torch.compile(folded)
        modes.append(("embedder+compile", run(compiled, x_cl, torch.inference_mode)))
    return modes


def paired_rates(modes, rounds: int, device: torch.device) -> dict[str, list[tuple[float, float]]]:
    """(seconds per batch, GEMM FLOP/s) pairs per mode, each batch timed between two GEMMs.

    The VM's speed drifts by +-20 % within seconds, so a fraction of the peak is only meaningful
    against a GEMM timed right beside it; the larger of the two adjacent GEMMs is the reference
    (conservative). Modes are interleaved, so drift hits all of them alike.
    """
    for _, fn in modes:  # warm-up: oneDNN primitive creation, allocator
        fn()
        sync(device)
    out = {name: [] for name, _ in modes}
    for _ in range(rounds):
        for name, fn in modes:
            before = gemm_rate(device)
            t = best_time(fn, 1, warmup=0, device=device)
            out[name].append((t, max(before, gemm_rate(device))))
    return out


def profile_embedder(width: int, batch: int, device: torch.device) -> None:
    """Operator table of the embedder's path: where the time goes besides the convolutions."""
    from torch.profiler import ProfilerActivity, profile

    name, fn = inference_modes(width, batch, device, False)[-1]
    fn()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    print(f"profile of width {width}, batch {batch}, {name}:")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10))


def _autograd_wrap(x: torch.Tensor, n: int = 1) -> torch.Tensor:
    """The sector wrap before issue 13: a plain cat, whose backward autograd builds."""
    return torch.cat([x[..., -n:], x, x[..., :n]], dim=-1)


def training_modes(width: int, batch: int, device: torch.device):
    """(mode, one joint training step) for the training paths compared side by side.

    One step: `batch` triplets, radar and lidar (6 x batch images), forward and backward through
    the shared U-Net, batch-hard loss, Adam.
    """
    torch.manual_seed(0)
    net = PlaceNetwork(load_config("cpu", environ={}).model.model_copy(
        update={"base_channels": width})).to(device).train()  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    radar = torch.rand(3 * batch, 40, 120, device=device)
    lidar = (torch.rand(3 * batch, 40, 120, device=device) > 0.9).float()
    place = torch.arange(3 * batch, device=device) % batch
    positive = place[:, None] == place[None, :]

    def step(wrap, precision: str) -> Callable[[], None]:
        def f() -> None:
            saved, unet.wrap_sectors = unet.wrap_sectors, wrap
            try:
                with autocast(device, precision):
                    sr, sl = net.signatures_joint(radar, lidar)
                loss = batch_hard_joint_loss(sr, sl, positive, ~positive)
                opt.zero_grad()
                loss.backward()
                opt.step()
            finally:
                unet.wrap_sectors = saved

        return f

    return [
        ("float32, autograd wrap (before)", step(_autograd_wrap, "float32")),
        ("float32, own wrap backward", step(unet.wrap_sectors, "float32")),
        ("bfloat16, own wrap backward", step(unet.wrap_sectors, "bfloat16")),
    ]


def training_table(widths: list[int], batch: int, rounds: int, device: torch.device) -> None:
    """Training images/s per mode, modes interleaved round by round, median over rounds."""
    print(f"| width | mode | seconds/step ({batch} triplets) | images/s | vs before |")
    print("|---|---|---|---|---|")
    for width in widths:
        modes = training_modes(width, batch, device)
        times: dict[str, list[float]] = {name: [] for name, _ in modes}
        for _, fn in modes:
            fn()  # warm-up
        for _ in range(rounds):
            for name, fn in modes:
                times[name].append(best_time(fn, 1, warmup=0, device=device))
        base = statistics.median(times[modes[0][0]])
        for name, ts in times.items():
            t = statistics.median(ts)
            print(f"| {width} | {name} | {t:.3f} | {6 * batch / t:.0f} | {base / t:.2f}x |")
    print()


def invariance(width: int = 16, shifts=(1, 3, 4, 8, 13, 16, 60)) -> None:
    """How far a yaw (sector shift) moves the signature, relative to the distance between places.

    Random sparse images (10 % occupied, like lidar scan contexts), a seeded network with
    BatchNorm statistics from one training-mode pass; circular vs the published zero padding.
    """
    print("| padding | " + " | ".join(f"shift {s}" for s in shifts) + " |")
    print("|---|" + "---|" * len(shifts))
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(16, 1, 40, 120, generator=g) < 0.1).float()
    y = (torch.rand(16, 1, 40, 120, generator=g) < 0.1).float()
    for circular in (True, False):
        torch.manual_seed(0)
        net = UNet(width, circular).train()
        with torch.no_grad():
            net(torch.cat([x, y]))
            net.eval()
            sx = fft_signature(net(x))
            apart = (fft_signature(net(y)) - sx).norm(dim=1)
            moved = [(fft_signature(net(torch.roll(x, s, -1))) - sx).norm(dim=1) for s in shifts]
            ratios = [float((m / apart).mean()) for m in moved]
        name = "circular" if circular else "zeros (published)"
        print(f"| {name} | " + " | ".join(f"{r:.2e}" for r in ratios) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 rounds, no paper-preset training")
    ap.add_argument("--rounds", type=int, default=None, help="timing rounds (default 7, quick 3)")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--widths", default=None, help="comma-separated (default: 64, 16, cpu's)")
    ap.add_argument("--profile", action="store_true", help="operator table at width 64")
    ap.add_argument("--invariance-only", action="store_true", help="only the yaw-shift table")
    ap.add_argument("--training-only", action="store_true", help="only the training table")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.invariance_only:
        invariance()
        return
    device = pick_device()
    rounds = args.rounds or (3 if args.quick else 7)
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"batch {args.batch}, {rounds} rounds\n")  # fmt: skip
    cpu_width = load_config("cpu", environ={}).model.base_channels
    train_widths = sorted({cpu_width, 16} | (set() if args.quick else {64}))
    if args.training_only:
        training_table(train_widths, 16, rounds, device)
        return
    if args.profile:
        profile_embedder(64, args.batch, device)
    widths = [int(w) for w in args.widths.split(",")] if args.widths else [64, 16, cpu_width]
    print(
        "Fractions: conv FLOP/s over a float32 2048^3 GEMM timed beside each batch; median "
        "(min-max) over rounds.\n"
    )
    print(
        "| width | mode | signatures/s | GFLOP/s | GEMM GFLOP/s | fraction of GEMM | vs no_grad |"
    )
    print("|---|---|---|---|---|---|---|")
    for width in sorted(set(widths), reverse=True):
        flops = args.batch * conv_flops_per_image(width)
        modes = inference_modes(width, args.batch, device, args.compile)
        results = paired_rates(modes, rounds, device)
        base = statistics.median(t for t, _ in results["no_grad"])
        for name, pairs in results.items():
            t = statistics.median(t for t, _ in pairs)
            gemm = statistics.median(g for _, g in pairs)
            frac = [flops / t_ / g for t_, g in pairs]
            print(f"| {width} | {name} | {args.batch / t:.1f} | {flops / t / 1e9:.1f} | "
                  f"{gemm / 1e9:.0f} | {statistics.median(frac):.0%} "
                  f"({min(frac):.0%}-{max(frac):.0%}) | {base / t:.2f}x |")  # fmt: skip
    print()
    training_table(train_widths, 16, rounds, device)
    invariance()


if __name__ == "__main__":
    main()
