"""Where a result came from: the card, jax, the commit and the date, recorded beside it."""

from __future__ import annotations

import os
import subprocess
import time

import jax


def commit() -> str:
    """The checkout's short commit; $COMMIT where there is no git (the GPU machine gets a copy of
    the tree without .git)."""
    if os.environ.get("COMMIT"):
        return os.environ["COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def record(command: str) -> dict:
    return {"card": jax.devices()[0].device_kind, "jax": jax.__version__, "commit": commit(),
            "date": time.strftime("%Y-%m-%d"), "command": command}
