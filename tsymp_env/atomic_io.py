"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Every writer here writes a temporary file in the destination's folder (so the final
rename stays on one file system), flushes it to disk, then moves it over the
destination with :func:`os.replace`. If serialisation fails or the process is
interrupted before the rename, the destination keeps its previous content and the
temporary file is removed (when Python gets the chance to clean up).
"""

from __future__ import annotations

import contextlib
import json
import os
import uuid
from collections.abc import Callable, Iterator
from typing import IO, Any

import numpy as np

__all__ = ["atomic_open", "write_json", "write_npz", "write_text"]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", *,
                encoding: str | None = "utf-8") -> Iterator[IO[Any]]:
    """Opens a temporary file that replaces `path` when the ``with`` block succeeds.

    Args:
        path: The destination file; its folder must exist.
        mode: ``"w"`` (text) or ``"wb"`` (binary).
        encoding: Text encoding (ignored in binary mode).

    Yields:
        The open temporary file, in the destination's folder.

    Raises:
        ValueError: If `mode` is neither ``"w"`` nor ``"wb"``.
        FileNotFoundError: If the destination's folder does not exist.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"`mode` must be one of ['w', 'wb'], got {mode!r}")
    path = os.fspath(path)
    folder, base = os.path.split(path)
    # A unique hidden name: concurrent writers of one file never share a temporary.
    tmp = os.path.join(folder, f".{base}.{uuid.uuid4().hex[:12]}.tmp")
    exclusive = "x" if mode == "w" else "xb"
    with open(tmp, exclusive, encoding=None if "b" in mode else encoding) as f:
        try:
            yield f
            f.flush()
            os.fsync(f.fileno())
        except BaseException:
            f.close()
            os.remove(tmp)
            raise
    try:
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def write_text(path: str | os.PathLike[str], text: str) -> str:
    """Writes `text` (UTF-8) to `path` atomically and returns the path as a string."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return os.fspath(path)


def write_json(path: str | os.PathLike[str], data: Any, *, indent: int | None = 1,
               default: Callable[[Any], Any] | None = None) -> str:
    """Writes `data` as JSON to `path` atomically and returns the path as a string.

    Args:
        path: The destination file; its folder must exist.
        data: Anything :func:`json.dump` accepts (with `default`).
        indent: JSON indentation, as in :func:`json.dump`.
        default: Converter for values JSON does not know, as in :func:`json.dump`.

    Raises:
        TypeError: If `data` holds a value JSON cannot write; `path` is left untouched.
    """
    with atomic_open(path, "w") as f:
        json.dump(data, f, indent=indent, default=default)
    return os.fspath(path)


def write_npz(path: str | os.PathLike[str], **arrays: Any) -> str:
    """Writes `arrays` as an uncompressed ``.npz`` archive (no pickle) to `path` atomically.

    The archive is written to exactly `path`: no ``.npz`` suffix is appended.

    Raises:
        ValueError: If an array holds Python objects (pickling is refused); `path` is
            left untouched.
    """
    with atomic_open(path, "wb") as f:
        np.savez(f, allow_pickle=False, **arrays)
    return os.fspath(path)
