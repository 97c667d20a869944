"""Checkpoints that are always whole on disk and load with ``torch.load(weights_only=True)``.

A checkpoint holds the unwrapped model state, optimizer, scheduler, epoch/step/sampler position, every RNG state
and the resolved config as plain containers. It is written to a temporary file in the same folder, flushed to disk,
then renamed over the target, so a killed process leaves either the old file or the new one, never half of one.
A file that fails to load (truncated by a full disk, copied half-way) is skipped by :func:`latest_checkpoint`.
"""

from __future__ import annotations

import hashlib
import os
import random
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cml.errors import MissingPathError, UserError

CHECKPOINT_FORMAT = "cml.checkpoint/1"


def rng_state() -> dict[str, Any]:
    """Every RNG the training loop draws from, as tensors and plain containers."""
    # third-party code may draw from the legacy global state
    np_state: tuple[Any, ...] = np.random.get_state(legacy=True)  # type: ignore[assignment]  # noqa: NPY002
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {"key": np_state[0], "state": torch.from_numpy(np_state[1].astype(np.int64)), "pos": np_state[2],
                  "has_gauss": np_state[3], "gauss": np_state[4]},  # fmt: skip
        "python": _python_state_to_plain(random.getstate()),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    legacy = (n["key"], n["state"].numpy().astype(np.uint32), int(n["pos"]), int(n["has_gauss"]), float(n["gauss"]))
    np.random.set_state(legacy)  # noqa: NPY002
    random.setstate(_python_state_from_plain(state["python"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _python_state_to_plain(state: tuple) -> dict[str, Any]:
    version, internal, gauss = state
    return {"version": version, "internal": torch.tensor(internal, dtype=torch.int64), "gauss": gauss}


def _python_state_from_plain(plain: dict[str, Any]) -> tuple:
    return (plain["version"], tuple(int(v) for v in plain["internal"].tolist()), plain["gauss"])


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` atomically to ``path`` (temporary file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {"format": CHECKPOINT_FORMAT, **state}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


def read_checkpoint_file(path: str | Path, map_location: str | torch.device = "cpu") -> Any:
    """``torch.load(path, weights_only=True)`` with every way a file can be unusable turned into one clear error.

    Raises:
        MissingPathError: when ``path`` does not exist; UserError: naming the file when it is a folder, an ONNX
        model, empty, truncated, or not a torch file.
    """
    path = Path(path)
    if not path.exists():
        raise MissingPathError(f"{path}: checkpoint file not found")
    if path.is_dir():
        raise UserError(f"{path} is a folder, not a checkpoint file (the run's checkpoints are in checkpoints/*.pt)")
    if path.suffix == ".onnx":
        raise UserError(f"{path} is an ONNX model, not a checkpoint (cml-eval takes it as onnx={path})")
    if path.stat().st_size == 0:
        raise UserError(f"{path}: not a readable checkpoint (the file is empty)")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # truncated zip, pickle error, ...
        detail = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise UserError(f"{path}: not a readable checkpoint ({type(e).__name__}: {detail[:200]})") from e


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint`.

    Raises:
        UserError: naming the file when it is not a whole cml checkpoint (a ``ValueError``).
    """
    state = read_checkpoint_file(path, map_location)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise UserError(f"{path}: not a cml checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})")
    return state


def file_sha256(path: str | Path) -> str:
    """sha256 of a file's bytes (which exact file a run started from or a card describes)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def weights_fingerprint(model: torch.nn.Module) -> str:
    """sha256 of a model's parameters and buffers as it computes with them (names, dtypes, shapes, values).

    Two files that load into the same weights share it whatever else they hold (provenance, optimizer state); an fp16
    file and the fp32 checkpoint it was rounded from do not.
    """
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        digest.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    return digest.hexdigest()


def prune_epoch_checkpoints(directory: str | Path, keep: int | None) -> list[Path]:
    """Delete all but the newest ``keep`` ``epoch_NNN.pt`` files in ``directory`` (``None``: keep all).

    ``last.pt``, ``best.pt`` and ``best_<stage>.pt`` are never touched. Returns the deleted files.
    """
    if keep is None:
        return []
    epochs = sorted(Path(directory).glob("epoch_*.pt"), key=lambda p: (len(p.stem), p.stem))
    doomed = epochs[: max(0, len(epochs) - keep)]
    for p in doomed:
        p.unlink(missing_ok=True)
    return doomed


def latest_checkpoint(directory: str | Path) -> tuple[Path, dict[str, Any]] | None:
    """The most advanced loadable checkpoint in ``directory`` (``last.pt`` and ``epoch_*.pt``), or None.

    Checkpoints that fail to load are skipped, so a half-written file is never used.
    """
    directory = Path(directory)
    best: tuple[tuple[int, int], Path, dict[str, Any]] | None = None
    for p in sorted(directory.glob("*.pt")):
        if p.name == "best.pt":
            continue
        try:
            state = load_checkpoint(p)
        except UserError:
            continue
        key = (int(state.get("global_step", -1)), 1 if p.name == "last.pt" else 0)
        if best is None or key > best[0]:
            best = (key, p, state)
    return None if best is None else (best[1], best[2])
