"""The CLI's commands, one module per concern (see agent/cli/main.py)."""

from __future__ import annotations

import json

from rich.console import Console


def print_metrics(console: Console, metrics: dict, json_out: bool,
                  skip: tuple[str, ...] = ()) -> None:  # fmt: skip
    """A benchmark's result: a key/value listing (unless --json), then its JSON line on stdout,
    always the last line (docs/design/cli.md)."""
    if not json_out:
        width = max((len(k) for k in metrics), default=0)
        for k, v in metrics.items():
            if k not in skip:
                console.print(f"{k:>{width}}: {v}")
    print(json.dumps(metrics))
