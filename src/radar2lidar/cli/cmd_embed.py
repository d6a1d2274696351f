"""radar2lidar embed: compute radar and lidar signatures for every frame of a prepared sequence."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import console, friendly_errors, reflow


@friendly_errors
def embed_command(
    prepared: Annotated[
        Path, typer.Option("--prepared", help="Prepared sequence (.npz) to embed.", exists=True)
    ],
    out: Annotated[Path, typer.Option("--out", help="Signatures file to write (.npz).")],
    checkpoint: Annotated[
        Path | None,
        typer.Option(
            "--checkpoint",
            help="Training run (or one of its epoch directories); default: the shipped "
            "pretrained model.",
        ),
    ] = None,
    batch_size: Annotated[int, typer.Option(help="Images per forward pass.", min=1)] = 256,
    device: Annotated[
        str | None, typer.Option(help="torch device, e.g. cpu or cuda (default: CUDA if present).")
    ] = None,
) -> None:
    """Compute the FFT signatures of every frame, for both sensors, in one .npz.

    Keys: radar [N, D], lidar [N, D], poses [N, 3], timestamps [N], method, name,
    signature_size and members (D = members x signature_size^2: 1,024 for one network of the
    paper's 32 x 32, 2,048 for the shipped two-member model).

    Load it with [bold]np.load(path)[/] (no pickles needed), or with
    radar2lidar.inference.embedder.load_signatures, which also checks every shape and dtype.
    Without --checkpoint it uses the shipped pretrained model, and says so.

    [bold]Example[/]:

        radar2lidar embed --checkpoint runs/joint --prepared prep/s2.npz --out sigs/s2.npz
    """
    from radar2lidar.inference.embedder import embed_sequence, load_embedder, save_signatures
    from radar2lidar.inference.pretrained import joint_run
    from radar2lidar.preprocessing.store import load_prepared

    embedder = load_embedder(joint_run(checkpoint, log=console.print), device)
    seq = load_prepared(prepared)
    if (seq.config.rings, seq.config.sectors) != embedder.shape:
        from radar2lidar.errors import DatasetError

        raise DatasetError(
            prepared,
            f"images are {seq.config.rings}x{seq.config.sectors}, the model was trained on "
            f"{embedder.shape[0]}x{embedder.shape[1]}",
        )
    sigs = embed_sequence(embedder, seq, batch_size)
    size = embedder.network.signature_size
    save_signatures(out, sigs, embedder.method, seq.name, size, embedder.members)
    console.print(f"[green]wrote[/] {out}: {len(seq)} frames, {sigs['radar'].shape[1]} values each")


def register(app: typer.Typer) -> None:
    app.command("embed", help=reflow(embed_command.__doc__))(embed_command)
