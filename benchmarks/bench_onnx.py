"""ONNX export: onnxruntime against PyTorch on this CPU, in signatures per second, one run.

Each round times every contender back to back on the same images, so the ratios hold on a
shared, noisy machine. Contenders, all exported from the same folded network:

- pytorch: `Embedder.signatures` (what every command uses);
- onnxruntime: the file `radar2lidar export` writes (matrix-product DFT, padded convolutions);
- onnxruntime, DFT op: the same graph with torch's own FFT, exported as ONNX's DFT operator;
- onnxruntime, edge sums: the same graph traced without gradients, where CircularConv3x3 adds
  the wrapped columns in place (ScatterND between Transposes in ONNX).

The last two are the choices `inference/onnx_export.py` did not make; each is reported with its
largest difference from PyTorch too.

    python benchmarks/bench_onnx.py                       # shipped model, batch 1 and 64
    python benchmarks/bench_onnx.py --widths 64 --rounds 3  # also the paper's width (random)
    python benchmarks/bench_onnx.py --no-variants          # only what export writes
    python benchmarks/bench_onnx.py --profile --rounds 1 --threads 1   # time per ONNX op type
"""

from __future__ import annotations

import argparse
import collections
import json
import statistics
import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch

from radar2lidar.config import load_config
from radar2lidar.inference.embedder import Embedder, load_embedder
from radar2lidar.inference.onnx_export import (
    SignatureGraph,
    export_graph,
    max_differences,
    onnx_session,
    to_onnx,
)
from radar2lidar.inference.pretrained import pretrained_dir
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.signature import fft_signature


class FFTGraph(SignatureGraph):
    """The exported graph with torch's FFT instead of the matrix products."""

    def forward(self, polar_image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        embedding = self.unets[0](polar_image.unsqueeze(1))[:, 0]  # one network's
        return fft_signature(embedding, self.left.shape[0] // 2), embedding


def random_embedder(width: int) -> Embedder:
    """A folded network of `width` with initial weights: speed does not depend on them."""
    torch.manual_seed(0)
    cfg = load_config("cpu", overrides=[f"model.base_channels={width}"], environ={})
    shape = (cfg.representation.rings, cfg.representation.sectors)
    return Embedder(PlaceNetwork(cfg.model).eval(), "joint", torch.device("cpu"), shape)


def rate(fn: Callable[[], object], batch: int, min_seconds: float) -> float:
    """Signatures per second of `fn` (one batch a call), over at least `min_seconds`."""
    calls, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < min_seconds or calls == 0:
        fn()
        calls += 1
    return batch * calls / elapsed


def contenders(embedder: Embedder, variants: bool) -> dict[str, tuple[object, float]]:
    """name -> (onnxruntime session, export seconds) of each exported graph."""
    t0 = time.perf_counter()
    out = {"onnxruntime": (to_onnx(embedder), time.perf_counter() - t0)}
    if variants:
        example = torch.zeros(2, *embedder.shape)
        for name, graph, padded in (
            ("onnxruntime, DFT op", FFTGraph(embedder, "radar"), True),
            ("onnxruntime, edge sums", SignatureGraph(embedder, "radar"), False),
        ):
            t0 = time.perf_counter()
            out[name] = (export_graph(graph, example, padded_conv=padded), time.perf_counter() - t0)
    return out


def op_shares(model, images: np.ndarray, threads: int, runs: int = 3) -> list[tuple[str, float]]:
    """onnxruntime's own profile of `model` on `images`: (op type, share of kernel time)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.enable_profiling = True
    with tempfile.TemporaryDirectory() as tmp:
        options.profile_file_prefix = f"{tmp}/ort"
        session = ort.InferenceSession(model.SerializeToString(), options)
        for _ in range(runs):
            session.run(None, {"polar_image": images})
        with open(session.end_profiling()) as f:
            events = json.load(f)
    times: collections.Counter[str] = collections.Counter()
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            times[e["args"]["op_name"]] += e["dur"]
    total = sum(times.values())
    return [(op, t / total) for op, t in times.most_common(4)]


def bench_model(label: str, embedder: Embedder, args: argparse.Namespace) -> None:
    models = contenders(embedder, args.variants)
    sessions = {name: onnx_session(m, args.threads) for name, (m, _) in models.items()}
    check = np.random.default_rng(0).random((16, *embedder.shape), dtype=np.float32)
    print(f"\n## {label}: {args.threads} threads, {args.rounds} rounds of {args.seconds} s each")
    for name, (_, seconds) in models.items():
        diff = max_differences(sessions[name], embedder, check, "radar")
        print(
            f"{name}: exported in {seconds:.1f} s, max |onnxruntime - PyTorch| "
            f"signature {diff['signature']:.2g}, embedding {diff['embedding']:.2g}"
        )
    for batch in args.batches:
        images = np.random.default_rng(batch).random((batch, *embedder.shape), dtype=np.float32)
        runs: dict[str, Callable[[], object]] = {
            "pytorch": lambda images=images: embedder.signatures(images, "radar")
        }
        for name, session in sessions.items():
            runs[name] = lambda s=session, images=images: s.run(
                ["signature"], {"polar_image": images}
            )
        for fn in runs.values():
            fn()  # warm-up: first-call allocations and onnxruntime's kernel choices
        rates: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(args.rounds):
            for name, fn in runs.items():
                rates[name].append(rate(fn, batch, args.seconds))
        print(f"\nbatch {batch} | signatures/s, median (min-max) | x pytorch, median of rounds")
        for name, values in rates.items():
            ratio = statistics.median(v / p for v, p in zip(values, rates["pytorch"], strict=True))
            print(
                f"  {name:24s} {statistics.median(values):8.1f} "
                f"({min(values):.1f}-{max(values):.1f}) | x{ratio:.2f}"
            )
        if args.profile:
            for name, (model, _) in models.items():
                shares = op_shares(model, images, args.threads)
                ops = {node.op_type for node in model.graph.node}
                print(
                    f"  profile: {name} ({len(model.graph.node)} nodes, "
                    f"{model.ByteSize() / 1e6:.1f} MB, {len(ops)} op types): "
                    + ", ".join(f"{op} {share:.0%}" for op, share in shares)
                )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--widths", type=int, nargs="*", default=[], help="also these widths, random")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--seconds", type=float, default=1.0, help="timed seconds per measurement")
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--no-variants", dest="variants", action="store_false")
    p.add_argument("--profile", action="store_true", help="onnxruntime's time per op type")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    shipped = load_embedder(pretrained_dir(), "cpu")
    bench_model("shipped model (sim2real, width 16)", shipped, args)
    for width in args.widths:
        bench_model(f"width {width}, random weights", random_embedder(width), args)


if __name__ == "__main__":
    main()
