"""Test helper: skip a test whose optional extra is not installed, naming the extra."""

from __future__ import annotations

from types import ModuleType

import pytest

EXTRAS = ("render", "rl", "rllib", "ipopt", "docs")


def needs_extra(module: str, extra: str) -> ModuleType:
    """Imports `module`, or skips the calling test (or module) with the extra to install.

    Args:
        module: The module to import, e.g. ``"stable_baselines3"``.
        extra: The extra of pyproject.toml that installs it, one of `EXTRAS`.
    """
    if extra not in EXTRAS:
        raise ValueError(f"`extra` must be one of {list(EXTRAS)}, got {extra!r}")
    return pytest.importorskip(module, reason=f"needs the `{extra}` extra: "
                                              f"pip install -e '.[{extra}]'")
