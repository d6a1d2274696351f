"""Model speed: inference signatures/s vs the machine's float32 GEMM peak, and training s/step.

Every figure is measured in the same run as its reference (the GEMM peak, or the baseline
inference mode), so ratios stay meaningful on a shared, noisy machine.

    /tmp/venv/bin/python benchmarks/bench_model.py            # everything (several minutes)
    /tmp/venv/bin/python benchmarks/bench_model.py --quick    # fewer repeats, no paper training
    /tmp/venv/bin/python benchmarks/bench_model.py --compile  # also try torch.compile
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from radar2lidar.config import load_config
from radar2lidar.model.losses import joint_triplet_loss
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.signature import fft_signature
from radar2lidar.model.unet import UNet, conv_flops_per_image
from radar2lidar.training.device import pick_device


def best_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Best wall time of `repeats` calls (the least disturbed by other processes)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return min(times)


def gemm_peak(device: torch.device, n: int = 2048, repeats: int = 5) -> float:
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    return 2 * n**3 / best_time(lambda: a @ b, repeats)


def inference_modes(width: int, batch: int, repeats: int, device: torch.device, compile_: bool):
    """(mode name, seconds per batch) for the inference variants we tried."""
    net = UNet(width).to(device).eval()
    x = torch.rand(batch, 1, 40, 120, device=device)

    def run(model: torch.nn.Module, inp: torch.Tensor, ctx) -> Callable[[], object]:
        def f():
            with ctx():
                return fft_signature(model(inp))

        return f

    modes = [
        ("no_grad", run(net, x, torch.no_grad)),
        ("inference_mode", run(net, x, torch.inference_mode)),
    ]
    net_cl = UNet(width).to(device).eval().to(memory_format=torch.channels_last)
    net_cl.load_state_dict(net.state_dict())
    x_cl = x.contiguous(memory_format=torch.channels_last)
    modes.append(("inference_mode+channels_last", run(net_cl, x_cl, torch.inference_mode)))
    if compile_:
        compiled = torch.compile(net)
        modes.append(("inference_mode+compile", run(compiled, x, torch.inference_mode)))
    # Interleave the modes (one timing of each per round) so load changes hit all alike.
    for _, fn in modes:
        fn()
        fn()
    best = {name: float("inf") for name, _ in modes}
    for _ in range(repeats):
        for name, fn in modes:
            best[name] = min(best[name], best_time(fn, 1, warmup=0))
    return [(name, best[name]) for name, _ in modes]


def train_step_time(preset: str, steps: int, device: torch.device) -> float:
    """Seconds per joint-training step (batch of triplets, both modalities, forward+backward)."""
    cfg = load_config(preset, environ={})
    b = cfg.training.batch_size
    net = PlaceNetwork(cfg.model).to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.training.lr)
    radar = torch.rand(3 * b, 40, 120, device=device)
    lidar = (torch.rand(3 * b, 40, 120, device=device) > 0.9).float()

    def step():
        sr, sl = net.signatures_joint(radar, lidar)
        parts = [{"radar": r, "lidar": li} for r, li in zip(sr.chunk(3), sl.chunk(3), strict=True)]
        loss = joint_triplet_loss(*parts, margin=cfg.training.margin)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return best_time(step, steps, warmup=1)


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
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--invariance-only", action="store_true", help="only the yaw-shift table")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.invariance_only:
        invariance()
        return
    device = pick_device()
    repeats = 3 if args.quick else 5
    # The peak is the best of GEMMs timed before and after each width's inference runs, so a
    # busy moment during one GEMM does not inflate the fractions.
    peak = gemm_peak(device, repeats=repeats)
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    rows = []
    cpu_width = load_config("cpu", environ={}).model.base_channels
    for width in sorted({64, 16, cpu_width}, reverse=True):
        rows.append((width, inference_modes(width, args.batch, repeats, device, args.compile)))
        peak = max(peak, gemm_peak(device, repeats=repeats))
    print(f"float32 GEMM 2048^3: {peak / 1e9:.1f} GFLOP/s (reference peak, same run)\n")
    print("| width | mode | signatures/s | GFLOP/s | fraction of GEMM peak | vs no_grad |")
    print("|---|---|---|---|---|---|")
    for width, results in rows:
        flops = conv_flops_per_image(width)
        base = results[0][1]
        for name, t in results:
            rate = args.batch / t
            print(f"| {width} | {name} | {rate:.0f} | {rate * flops / 1e9:.1f} | "
                  f"{rate * flops / peak:.0%} | {base / t:.2f}x |")  # fmt: skip
    print()
    print("| preset | width | batch (triplets) | seconds/step | images/s (fwd+bwd) |")
    print("|---|---|---|---|---|")
    for preset in ("cpu",) if args.quick else ("cpu", "paper"):
        cfg = load_config(preset, environ={})
        t = train_step_time(preset, 2 if preset == "paper" else repeats, device)
        imgs = 6 * cfg.training.batch_size
        print(f"| {preset} | {cfg.model.base_channels} | {cfg.training.batch_size} | {t:.3f} | "
              f"{imgs / t:.0f} |")  # fmt: skip
    print()
    invariance()


if __name__ == "__main__":
    main()
