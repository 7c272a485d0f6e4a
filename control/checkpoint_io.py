"""Checkpoints as safetensors (no pickle) with their config and training facts as JSON.

The JSON travels twice: inside the safetensors metadata (so one file is enough to rebuild a
model) and next to it as `<name>.json` (so a person can read what a checkpoint was trained on).
Every file is written atomically (a temporary file in the same folder, then a rename), so a
training run killed mid-save leaves the previous checkpoint whole. `save_state` / `load_state`
hold what resuming needs beyond the weights (optimizer, RNG states) with `torch.save`, read back
with `weights_only=True`.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch

from control.errors import UserError


def save_tensors(tensors: dict[str, torch.Tensor], path: str | Path, meta: dict) -> Path:
    from safetensors.torch import save_file

    path = Path(path)
    tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    write_atomic(path, lambda tmp: save_file(tensors, str(tmp), metadata={"g1talk": json.dumps(meta)}))
    write_atomic(path.with_suffix(".json"), lambda tmp: tmp.write_text(json.dumps(meta, indent=2)))
    return path


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call `write(tmp)` on a temporary file next to `path`, then rename it onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save_state(state: dict, path: str | Path) -> Path:
    """Resumable training state (tensors, numbers, strings, nested dicts), atomically."""
    return write_atomic(path, lambda tmp: torch.save(state, tmp))


def load_state(path: str | Path) -> dict:
    return torch.load(path, weights_only=True)


def rng_state(numpy_rng=None) -> dict:
    """torch's (and a numpy Generator's) RNG state as tensors and plain values."""
    state = {"torch": torch.get_rng_state()}
    if numpy_rng is not None:
        state["numpy"] = json.dumps(numpy_rng.bit_generator.state)
    return state


def restore_rng(state: dict, numpy_rng=None) -> None:
    """Undo `rng_state`: the run goes on drawing the numbers it would have drawn."""
    if "torch" in state:
        torch.set_rng_state(state["torch"])
    if numpy_rng is not None and "numpy" in state:
        numpy_rng.bit_generator.state = json.loads(state["numpy"])


def load_tensors(path: str | Path, error: type[UserError], what: str, hint: str
                 ) -> tuple[dict[str, torch.Tensor], dict]:  # fmt: skip
    """(tensors, meta) of a checkpoint; a missing or foreign file raises `error`."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise error(f"{what} checkpoint not found: {path} ({hint})")
    try:
        with safe_open(str(path), "pt") as f:
            meta = json.loads((f.metadata() or {}).get("g1talk", "{}"))
        tensors = load_file(str(path))
    except Exception as exc:
        raise error(f"{path} is not a {what} checkpoint ({exc})") from None
    return tensors, meta
