"""Checkpoints that never execute code: safetensors tensors plus JSON/YAML for everything else.

A run directory holds `config.yaml` (the whole configuration) and `checkpoints/epoch_NNNN/`,
one per finished epoch, each written atomically:
- `model.safetensors`: network weights, with the model config and method in its metadata
  (with `training.average_from_epoch`, the averaged weights, and `training.safetensors` the
  last step's, which a resumed run trains on from);
- `optimizer.safetensors`: Adam moments and the torch RNG state;
- `state.json`: epoch, optimizer hyper-parameters, scheduler state, loss history.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import yaml
from pydantic import ValidationError
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save
from torch import nn

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import atomic_directory, write_json_atomic

CONFIG_NAME = "config.yaml"
CHECKPOINTS = "checkpoints"
MODEL_FILE = "model.safetensors"
OPTIM_FILE = "optimizer.safetensors"
TRAINING_WEIGHTS_FILE = "training.safetensors"  # beside an averaged model: the last step's
STATE_FILE = "state.json"
_EPOCH_DIR = re.compile(r"^epoch_(\d{4,})$")


def read_run_config(run_dir: Path) -> Radar2LidarConfig:
    """The config a run was trained with (YAML, safe loader only)."""
    path = Path(run_dir) / CONFIG_NAME
    if not path.is_file():
        raise DatasetError(path, "not a training run: config.yaml is missing")
    try:
        return Radar2LidarConfig.model_validate(yaml.safe_load(path.read_text()))
    except (yaml.YAMLError, ValidationError, OSError, UnicodeDecodeError) as e:
        raise DatasetError(path, f"unreadable run config: {e}") from e


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete epoch directory (incomplete ones never get their final name)."""
    root = Path(run_dir) / CHECKPOINTS
    if not root.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in root.iterdir() if (m := _EPOCH_DIR.match(p.name))]
    return max(found)[1] if found else None


def checkpoint_epoch(ckpt: Path | None) -> int:
    """The epoch an epoch directory from `latest_checkpoint` holds; 0 for None."""
    return 0 if ckpt is None else int(_EPOCH_DIR.match(Path(ckpt).name).group(1))


_PICKLE_SUFFIXES = (".pt", ".pth", ".ckpt", ".pkl", ".pickle")
_SAFETENSORS_DTYPES = {torch.float32: "F32", torch.float64: "F64", torch.float16: "F16",
                       torch.bfloat16: "BF16", torch.int64: "I64", torch.int32: "I32"}  # fmt: skip


def refuse_pickle(path: Path) -> None:
    """Stop at any file that is (or is named as) a pickle: loading one can run any code."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(9)
    except OSError:
        head = b""
    safetensors = head[8:9] == b"{"  # 8-byte header length, then the JSON header
    pickled = head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05")
    zipped = head[:4] == b"PK\x03\x04"  # torch.save's zip of pickles
    if path.suffix.lower() in _PICKLE_SUFFIXES or (not safetensors and (pickled or zipped)):
        raise DatasetError(
            path,
            "is a PyTorch pickle (torch.save), and radar2lidar never unpickles files: a pickle "
            "can run any code. Load it yourself where you trust it and save its state dict with "
            "safetensors.torch.save_file, or train with `radar2lidar train`",
        )


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise DatasetError(path, "checkpoint file is missing")
    refuse_pickle(path)
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise DatasetError(path, f"not a readable safetensors file ({e})") from e


def _header(path: Path) -> dict[str, tuple[tuple[int, ...], str]]:
    """Names, shapes and dtypes from the safetensors header alone (no tensor data is read)."""
    if not path.is_file():
        raise DatasetError(path, "checkpoint file is missing")
    refuse_pickle(path)
    try:
        with safe_open(str(path), framework="pt") as f:
            slices = {name: f.get_slice(name) for name in f.keys()}  # noqa: SIM118 (not a dict)
            return {k: (tuple(v.get_shape()), v.get_dtype()) for k, v in slices.items()}
    except (SafetensorError, OSError, ValueError) as e:
        raise DatasetError(path, f"not a readable safetensors file ({e})") from e


def load_weights(path: Path, module: nn.Module) -> None:
    """Load weights into `module`, naming the file and the first mismatch if they don't fit.

    Names, shapes and dtypes are checked against the header before any tensor is read, so a
    file that does not fit is refused without allocating what it declares.
    """
    path = Path(path)
    header = _header(path)
    expected = module.state_dict()
    missing = sorted(set(expected) - set(header))
    extra = sorted(set(header) - set(expected))
    if missing or extra:
        raise DatasetError(
            path,
            f"weights do not fit this model (missing {missing[:3]}, unexpected {extra[:3]}); "
            "was it trained with another model.variant or method?",
        )
    for key, value in expected.items():
        shape, dtype = header[key]
        if shape != tuple(value.shape):
            raise DatasetError(
                path,
                f"{key} has shape {shape}, the model expects "
                f"{tuple(value.shape)}; was it trained with another model.base_channels?",
            )
        if dtype != _SAFETENSORS_DTYPES.get(value.dtype, dtype):
            raise DatasetError(
                path, f"{key} is {dtype}, the model expects {_SAFETENSORS_DTYPES[value.dtype]}"
            )
    module.load_state_dict(_load_tensors(path))


def _split_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, entry in state["state"].items():
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{idx}.{name}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(idx), {})[name] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _join_optimizer(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("state."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = value
    for idx, entry in meta["scalars"].items():
        state.setdefault(int(idx), {}).update(entry)
    return {"state": state, "param_groups": meta["param_groups"]}


def save_safetensors(
    tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str] | None = None
) -> None:
    """safetensors.torch.save_file, with the metadata in sorted order: safetensors writes it from
    a hash map, in an order that changes from run to run, so the same weights would give files
    that differ in bytes (and a resumed run could not be checked against an uninterrupted one)."""
    data = save(tensors, metadata=metadata)
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])
    if "__metadata__" in header:
        header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode()
    if len(text) <= n:  # the same entries reordered: the same length, padded as before
        data = data[:8] + text.ljust(n) + data[8 + n :]
    Path(path).write_bytes(data)


def _weights_metadata(cfg: Radar2LidarConfig, epoch: int) -> dict[str, str]:
    """What `load_embedder` checks a weights file against its run's config.yaml with."""
    return {
        "format": "radar2lidar-weights-1",
        "method": cfg.training.method,
        "model_config": cfg.model.model_dump_json(),
        "epoch": str(epoch),
    }


def save_checkpoint(
    run_dir: Path,
    epoch: int,
    network: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    cfg: Radar2LidarConfig,
    history: list[dict[str, Any]],
    averaged: nn.Module | None = None,
    averaged_steps: int = 0,
) -> Path:
    """Write checkpoints/epoch_NNNN atomically; returns its path. With `averaged` weights (over
    `averaged_steps` steps) those are the model, and `network`'s, which training goes on from,
    are kept beside it."""
    final = Path(run_dir) / CHECKPOINTS / f"epoch_{epoch:04d}"

    def tensors(module: nn.Module) -> dict[str, torch.Tensor]:
        return {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}

    weights = tensors(network if averaged is None else averaged)
    meta = _weights_metadata(cfg, epoch)
    opt_tensors, opt_meta = _split_optimizer(optimizer.state_dict())
    opt_tensors["rng.torch"] = torch.get_rng_state()
    with atomic_directory(final) as tmp:
        save_safetensors(weights, tmp / MODEL_FILE, meta)
        save_safetensors(opt_tensors, tmp / OPTIM_FILE)
        state = {
            "epoch": epoch,
            "optimizer": opt_meta,
            "scheduler": scheduler.state_dict(),
            "history": history,
        }
        if averaged is not None:
            save_safetensors(tensors(network), tmp / TRAINING_WEIGHTS_FILE, meta)
            state["averaged_steps"] = averaged_steps
        write_json_atomic(tmp / STATE_FILE, state)
    return final


def load_training_state(
    ckpt: Path,
    network: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
) -> dict[str, Any]:
    """Restore weights, optimizer, scheduler and RNG in place; returns the state.json content.
    `network` gets the weights training goes on from (not an average the model may be)."""
    ckpt = Path(ckpt)
    training = ckpt / TRAINING_WEIGHTS_FILE
    load_weights(training if training.is_file() else ckpt / MODEL_FILE, network)
    state_path = ckpt / STATE_FILE
    try:
        state = json.loads(state_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(state_path, f"unreadable training state ({e})") from e
    tensors = _load_tensors(ckpt / OPTIM_FILE)
    rng = tensors.pop("rng.torch", None)
    try:
        optimizer.load_state_dict(_join_optimizer(tensors, state["optimizer"]))
        scheduler.load_state_dict(state["scheduler"])
    except (KeyError, ValueError, RuntimeError) as e:
        raise DatasetError(
            ckpt / OPTIM_FILE, f"optimizer state does not fit this model ({e})"
        ) from e
    if rng is not None:
        torch.set_rng_state(rng)
    return state


def save_ensemble_checkpoint(
    run_dir: Path, member_runs: Sequence[Path], cfg: Radar2LidarConfig
) -> Path:
    """The members' last weights as one inference checkpoint of `run_dir` (`members.K.` before
    each name, model.safetensors only: an ensemble is not trained as one), at their epoch, with
    `cfg` (model.members of them) as the run's config.yaml. Written atomically; returns it."""
    weights = []
    for run in member_runs:
        ckpt = latest_checkpoint(run)
        if ckpt is None:
            raise DatasetError(Path(run), "no finished checkpoint to join into the ensemble")
        weights.append(ckpt / MODEL_FILE)
    epochs = {checkpoint_epoch(w.parent) for w in weights}
    if len(epochs) != 1:
        raise DatasetError(Path(run_dir), f"its members stopped at different epochs {epochs}")
    epoch = epochs.pop()
    tensors = {
        f"members.{k}.{name}": value
        for k, path in enumerate(weights)
        for name, value in _load_tensors(path).items()
    }
    final = Path(run_dir) / CHECKPOINTS / f"epoch_{epoch:04d}"
    final.parent.mkdir(parents=True, exist_ok=True)
    cfg.save(Path(run_dir) / CONFIG_NAME)
    with atomic_directory(final) as tmp:
        save_safetensors(tensors, tmp / MODEL_FILE, _weights_metadata(cfg, epoch))
    return final
