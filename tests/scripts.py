"""Test helper: import a script of the repository (benchmarks/, examples/) by its path."""

from __future__ import annotations

import importlib.util
import pathlib
from types import ModuleType

ROOT = pathlib.Path(__file__).resolve().parents[1]


def load_script(relative_path: str) -> ModuleType:
    """The module of `relative_path` (from the repository root), freshly executed."""
    path = ROOT / relative_path
    name = path.stem + "_under_test"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
