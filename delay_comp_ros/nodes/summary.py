"""Summary files: a node's state as one JSON object, written atomically."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def write_summary(path: str, data: dict[str, Any]) -> None:
    """Write data as JSON to path (``<path>.tmp``, then os.replace); nothing for an empty path."""
    if not path:
        return
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, target)
