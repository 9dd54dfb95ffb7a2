"""The scripts under experiments/ as modules, for their tests (they are not a package)."""

import importlib.util
import sys
from pathlib import Path


def load(name: str):
    """experiments/NAME.py, registered in sys.modules first, as dataclasses need it to be."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, Path(__file__).parents[1] / "experiments" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod
