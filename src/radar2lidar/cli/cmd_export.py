"""radar2lidar export: the folded inference network as an ONNX file for robot-side runtimes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from radar2lidar.cli.common import check_choice, console, friendly_errors, reflow


@friendly_errors
def export_command(
    onnx_path: Annotated[Path, typer.Option("--onnx", help="ONNX file to write (.onnx).")],
    run: Annotated[
        Path | None,
        typer.Argument(
            help="Training run (or one of its epoch directories); default: the shipped "
            "pretrained model.",
            exists=True,
        ),
    ] = None,
    modality: Annotated[
        str | None,
        typer.Option(
            help="radar or lidar: which sensor's network, for runs with one per sensor "
            "(a shared network's file serves both)."
        ),
    ] = None,
) -> None:
    """Export the network, polar image to signature, as ONNX with a dynamic batch dimension.

    Input polar_image float32 \\[batch, rings, sectors] in [0, 1]; outputs signature float32
    \\[batch, members x 1024] and embedding float32 \\[batch, members x rings, sectors] (an
    ensemble's members side by side: 2 for the shipped model). The model's metadata holds the
    polar grid, the method, the members, the sensors it serves and the weights' SHA-256. Every
    export is checked with onnx.checker and against PyTorch in onnxruntime (within 1e-4) before
    it is written. Needs the optional extra: pip install 'radar2lidar\\[onnx]'.

    [bold]Example[/]:

        radar2lidar export --onnx sim2real.onnx
        radar2lidar export runs/joint --onnx joint.onnx
    """
    from radar2lidar.inference.onnx_export import require_onnx

    if modality is not None:
        from radar2lidar.vocabulary import MODALITIES

        check_choice(modality, MODALITIES, "--modality")
    require_onnx()  # before loading anything, so a missing extra is the first thing said

    from radar2lidar.inference.embedder import load_embedder
    from radar2lidar.inference.onnx_export import (
        BATCH,
        INPUT,
        OUTPUTS,
        check_against_embedder,
        served_modalities,
        to_onnx,
    )
    from radar2lidar.inference.pretrained import joint_run
    from radar2lidar.io_utils import write_bytes_atomic

    embedder = load_embedder(joint_run(run, log=console.print), "cpu")
    model = to_onnx(embedder, modality)
    diffs = check_against_embedder(model, embedder, modality)
    blob = model.SerializeToString()
    write_bytes_atomic(onnx_path, blob)
    (rings, sectors), stacked = embedder.shape, embedder.embedding_shape
    io = (
        f"{INPUT} float32 [{BATCH}, {rings}, {sectors}] -> {OUTPUTS[0]} float32 "
        f"[{BATCH}, {embedder.network.signature_dim}], {OUTPUTS[1]} float32 "
        f"[{BATCH}, {stacked[0]}, {stacked[1]}]"
    )
    served = "/".join(served_modalities(embedder, modality))
    console.print(
        f"[green]wrote[/] {escape(str(onnx_path))} ({len(blob) / 1e6:.1f} MB) for {served}: "
        + escape(io)
    )
    console.print(
        "max |onnxruntime - PyTorch|: "
        + ", ".join(f"{name} {value:.2g}" for name, value in diffs.items())
    )


def register(app: typer.Typer) -> None:
    app.command("export", help=reflow(export_command.__doc__))(export_command)
