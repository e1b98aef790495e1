"""Training checkpoints without pickle: a pytree's leaves plus JSON metadata in one ``.npz``.

A checkpoint holds every leaf of the trainer state (parameters, optimizer state,
step, PRNG key, best-loss parameters, ...) as ``leaf_00000``, ``leaf_00001``, ... in
``jax.tree_util`` order, and ``meta``: a 0-d string array of JSON with ``format``
("tsymp-checkpoint"), ``version``, the config, the task index, the history and
anything else the trainer records. The tree *structure* is not stored: the loader
gets a template state (built from the same config) and checks that every leaf's
shape and dtype match, so a checkpoint of another config or scenario is rejected
with a message instead of being misread. Files are written atomically
(:func:`tsymp_env.atomic_io.write_npz`), so an interrupted save never leaves a broken file.
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any

import jax
import numpy as np

from tsymp_env.atomic_io import write_npz

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "load_checkpoint", "save_checkpoint"]

CHECKPOINT_FORMAT = "tsymp-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.npz"


def _fail(path: str, message: str) -> ValueError:
    return ValueError(f"{path}: not a usable tsymp checkpoint: {message}")


def save_checkpoint(path: str | os.PathLike[str], state: Any, meta: dict[str, Any]) -> None:
    """Writes `state` (any pytree of arrays) and `meta` (JSON-serialisable) to `path`."""
    path = os.fspath(path)
    leaves = [np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(state)]
    full = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "n_leaves": len(leaves), **meta}
    arrays = {f"leaf_{i:05d}": leaf for i, leaf in enumerate(leaves)}
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    write_npz(path, meta=np.array(json.dumps(full)), **arrays)


def read_checkpoint_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON metadata of a checkpoint (validated format and version)."""
    path = os.fspath(path)
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise _fail(path, f"cannot read as .npz: {err}") from err
    with data:
        if "meta" not in data.files:
            raise _fail(path, "no `meta` entry")
        try:
            meta = json.loads(str(data["meta"]))
        except (json.JSONDecodeError, ValueError) as err:
            raise _fail(path, f"`meta` is not valid JSON: {err}") from err
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise _fail(path, f"`format` must be {CHECKPOINT_FORMAT!r}")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise _fail(path, f"`version` must be {CHECKPOINT_VERSION}, got {meta.get('version')!r}")
    return meta


def load_checkpoint(path: str | os.PathLike[str], template: Any) -> tuple[Any, dict[str, Any]]:
    """Reads a checkpoint into the structure of `template`.

    Args:
        path: The ``.npz`` file.
        template: A pytree with the expected structure, leaf shapes and dtypes.

    Returns:
        (state, meta).

    Raises:
        ValueError: If the file is not a tsymp checkpoint, or its leaves do not match
            `template` (another config, scenario size or optimizer phase).
    """
    path = os.fspath(path)
    meta = read_checkpoint_meta(path)
    leaves_t, treedef = jax.tree_util.tree_flatten(template)
    if meta.get("n_leaves") != len(leaves_t):
        raise _fail(path, f"it holds {meta.get('n_leaves')} arrays, the current run expects "
                          f"{len(leaves_t)} (different config or scenario?)")
    with np.load(path, allow_pickle=False) as data:
        leaves = []
        for i, ref in enumerate(leaves_t):
            name = f"leaf_{i:05d}"
            if name not in data.files:
                raise _fail(path, f"array {name} is missing")
            arr = data[name]
            ref = np.asarray(ref)
            if arr.shape != ref.shape or arr.dtype != ref.dtype:
                raise _fail(path, f"array {name} has shape {arr.shape} and dtype {arr.dtype}, "
                                  f"the current run expects {ref.shape} {ref.dtype} "
                                  f"(different config or scenario?)")
            leaves.append(jax.numpy.asarray(arr))
    return jax.tree_util.tree_unflatten(treedef, leaves), meta
