"""Atomic writes: the new content or the old one, never a broken file or a stray temporary."""

import json
import os

import numpy as np
import pytest

from tsymp_env.atomic_io import atomic_open, write_json, write_npz, write_text


def _listing(folder):
    return sorted(os.listdir(folder))


def test_write_text_creates_and_replaces(tmp_path):
    path = tmp_path / "a.txt"
    assert write_text(path, "one") == str(path)
    assert path.read_text(encoding="utf-8") == "one"
    write_text(str(path), "twö")
    assert path.read_text(encoding="utf-8") == "twö"
    assert _listing(tmp_path) == ["a.txt"]


def test_write_json_round_trips_with_indent_and_default(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"x": np.float32(1.5), "y": [1, 2]}, default=float)
    assert json.loads(path.read_text(encoding="utf-8")) == {"x": 1.5, "y": [1, 2]}
    assert "\n " in path.read_text(encoding="utf-8")  # indent=1 by default
    write_json(path, [1], indent=None)
    assert path.read_text(encoding="utf-8") == "[1]"


def test_interrupted_json_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"old": 1})
    # json.dump streams: the first keys reach the temporary file before the failure.
    with pytest.raises(TypeError, match="not JSON serializable"):
        write_json(path, {"a": list(range(1000)), "b": object()})
    assert json.loads(path.read_text(encoding="utf-8")) == {"old": 1}
    assert _listing(tmp_path) == ["r.json"]


def test_interrupt_inside_atomic_open_keeps_the_old_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt), atomic_open(path, "wb") as f:
        f.write(b"half of the new")
        raise KeyboardInterrupt
    assert path.read_bytes() == b"old"
    assert _listing(tmp_path) == ["f.bin"]


def test_atomic_open_writes_in_the_destination_folder(tmp_path):
    path = tmp_path / "f.txt"
    with atomic_open(path) as f:
        assert os.path.dirname(f.name) == str(tmp_path)
        assert not path.exists()  # nothing visible before the block ends
        f.write("x")
    assert path.read_text(encoding="utf-8") == "x"


def test_atomic_open_rejects_a_bad_mode_and_a_missing_folder(tmp_path):
    with pytest.raises(ValueError, match=r"`mode` must be one of \['w', 'wb'\], got 'a'"), \
            atomic_open(tmp_path / "f", "a"):
        pass
    with pytest.raises(FileNotFoundError):
        write_text(tmp_path / "missing" / "f.txt", "x")


def test_failed_rename_removes_the_temporary(tmp_path):
    target = tmp_path / "dir"
    target.mkdir()
    (target / "keep").write_text("x", encoding="utf-8")  # a non-empty folder cannot be replaced
    with pytest.raises(OSError):
        write_text(target, "x")
    assert _listing(tmp_path) == ["dir"]


def test_write_npz_round_trips_without_pickle_and_keeps_the_name(tmp_path):
    path = tmp_path / "plan.npz.part"  # no suffix appended
    a = np.arange(6.0).reshape(2, 3)
    write_npz(path, a=a, meta=np.array(json.dumps({"k": 1})))
    with np.load(path, allow_pickle=False) as data:
        np.testing.assert_array_equal(data["a"], a)
        assert json.loads(str(data["meta"])) == {"k": 1}
    assert _listing(tmp_path) == ["plan.npz.part"]


def test_write_npz_refuses_objects_and_keeps_the_old_archive(tmp_path):
    path = tmp_path / "c.npz"
    write_npz(path, a=np.ones(3))
    with pytest.raises(ValueError, match="allow_pickle"):
        write_npz(path, b=np.zeros(100), a=np.array([{"x": 1}], dtype=object))
    with np.load(path) as data:
        assert list(data) == ["a"]
        np.testing.assert_array_equal(data["a"], np.ones(3))
    assert _listing(tmp_path) == ["c.npz"]
