"""Checkpoints as safetensors (no pickle) with their config and training facts as JSON.

The JSON travels twice: inside the safetensors metadata (so one file is enough to rebuild a
model) and next to it as `<name>.json` (so a person can read what a checkpoint was trained on).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from control.errors import UserError


def save_tensors(tensors: dict[str, torch.Tensor], path: str | Path, meta: dict) -> Path:
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    save_file(tensors, str(path), metadata={"g1talk": json.dumps(meta)})
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2))
    return path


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
