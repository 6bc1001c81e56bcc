"""What the studies share: output folders and the --resume config check."""

from __future__ import annotations

import json
from pathlib import Path


def prepare_out_dir(out: str | Path) -> Path:
    p = Path(out)
    p.mkdir(parents=True, exist_ok=True)
    return p


def same_config(path: Path, config: dict) -> bool:
    """True if ``path`` holds exactly this JSON config (for --resume)."""
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()) == json.loads(json.dumps(config))
    except (OSError, json.JSONDecodeError):
        return False
