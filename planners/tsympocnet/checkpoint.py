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

:func:`params_to_arrays` and :func:`params_from_arrays` write a TL-SympNet's parameters
as plain named arrays (``params.K``, ``params.b``, ``params.mlp.weights.0``, ...,
``params.mlp.biases.0``, ...) and read them back with their shapes checked: the form in
which ``plan.npz`` carries the network of a plan (:func:`planners.plan.save_plan`).
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any

import jax
import numpy as np

from tsymp_env.atomic_io import write_npz

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "PARAMS_PREFIX", "load_checkpoint",
           "params_from_arrays", "params_to_arrays", "save_checkpoint"]

CHECKPOINT_FORMAT = "tsymp-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.npz"
PARAMS_PREFIX = "params."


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


def params_to_arrays(params: Any) -> dict[str, np.ndarray]:
    """A TL-SympNet's parameters as named plain arrays (``params.K``, ``params.mlp.weights.0``).

    Raises:
        TypeError: If `params` is not a :class:`planners.tsympocnet.network.TLSympNetParams`.
    """
    from planners.tsympocnet.network import TLSympNetParams

    if not isinstance(params, TLSympNetParams):
        raise TypeError(f"`params` must be TLSympNetParams (a TSympOCNet's), got "
                        f"{type(params).__name__}")
    p = PARAMS_PREFIX
    out = {f"{p}K": np.asarray(params.K), f"{p}b": np.asarray(params.b)}
    for kind in ("weights", "biases"):
        for i, leaf in enumerate(getattr(params.mlp, kind)):
            out[f"{p}mlp.{kind}.{i}"] = np.asarray(leaf)
    return out


def params_from_arrays(arrays: dict[str, np.ndarray], source: str = "params") -> Any:
    """The TL-SympNet parameters of :func:`params_to_arrays`'s arrays, shapes checked.

    Args:
        arrays: The ``params.*`` arrays (other keys are ignored).
        source: Named in error messages (e.g. the file).

    Raises:
        ValueError: If an array is missing, extra, not a finite float array, or its shape
            does not fit the network's layout.
    """
    from planners.tsympocnet.network import MLPParams, TLSympNetParams

    def fail(message: str) -> ValueError:
        return ValueError(f"{source}: not usable network parameters: {message}")

    p = PARAMS_PREFIX
    names = sorted(k for k in arrays if k.startswith(p))
    layers = sum(1 for k in names if k.startswith(f"{p}mlp.weights."))
    expected = sorted([f"{p}K", f"{p}b"] + [f"{p}mlp.{kind}.{i}" for kind in ("weights", "biases")
                                            for i in range(layers)])
    if names != expected or layers < 1:
        raise fail(f"the arrays must be {expected or [p + 'K', p + 'b', '...']}, got {names}")
    for name in names:
        a = arrays[name]
        if a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            raise fail(f"`{name}` must be a finite float array, got dtype {a.dtype}")
    K, b = arrays[f"{p}K"], arrays[f"{p}b"]
    if K.ndim == 5:  # per-drone blocks (modules, M, w, blocks, dim)
        if b.shape != K.shape[:3]:
            raise fail(f"`{p}K` with per-drone blocks has shape (modules, M, w, blocks, dim) "
                       f"= {K.shape}, so `{p}b` must have shape {K.shape[:3]}, got {b.shape}")
        rows = K.shape[1] * K.shape[2]
    elif K.ndim != 3 or b.shape != K.shape[:2]:
        raise fail(f"`{p}K` must have shape (modules, l, n) (or (modules, M, w, blocks, dim) "
                   f"with per-drone blocks) and `{p}b` (modules, l), got {K.shape} and "
                   f"{b.shape}")
    else:
        rows = K.shape[1]
    weights = [arrays[f"{p}mlp.weights.{i}"] for i in range(layers)]
    biases = [arrays[f"{p}mlp.biases.{i}"] for i in range(layers)]
    size = 1
    for i, (w, bias) in enumerate(zip(weights, biases)):
        if w.ndim != 3 or w.shape[:2] != (K.shape[0], size) or bias.shape != (K.shape[0],
                                                                              w.shape[2]):
            raise fail(f"layer {i} of the time MLPs has weights {w.shape} and biases "
                       f"{bias.shape}; expected ({K.shape[0]}, {size}, S) and ({K.shape[0]}, S)")
        size = w.shape[2]
    if size != rows:
        raise fail(f"the time MLPs end with {size} outputs, `{p}K` has l = {rows} rows")
    as_jax = jax.numpy.asarray
    return TLSympNetParams(K=as_jax(K), b=as_jax(b),
                           mlp=MLPParams(tuple(as_jax(w) for w in weights),
                                         tuple(as_jax(v) for v in biases)))
