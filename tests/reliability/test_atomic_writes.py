"""atomic_write, behind every file the package writes (cache, splits, tables, plots): a killed writer leaves only a
hidden temporary, and the next write of the same file removes it, but never a live writer's."""

import subprocess
import sys

import pytest

from peft_motion.data.cache import atomic_write
from peft_motion.training.benchmark.results import _atomic_write_text


def _dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


@pytest.mark.parametrize("writer", ["bytes", "text", "figure"])
def test_the_next_write_removes_temporaries_of_killed_writers_and_keeps_live_ones(tmp_path, writer):
    path = tmp_path / "plots" / "full_n4.png"
    path.parent.mkdir()
    orphan = path.with_name(f".{path.name}.{_dead_pid()}.abc123.tmp")
    live = path.with_name(f".{path.name}.1.def456.tmp")  # pid 1 is always alive
    other_file = path.with_name(f".other.png.{_dead_pid()}.abc123.tmp")
    for temporary in (orphan, live, other_file):
        temporary.write_bytes(b"half")
    if writer == "bytes":
        atomic_write(path, lambda handle: handle.write(b"done"))
    elif writer == "text":
        _atomic_write_text(path, "done")
    else:
        from matplotlib.figure import Figure

        from peft_motion.viz import save_figure

        save_figure(Figure(figsize=(1, 1)), path)
    assert path.is_file() and not orphan.exists()
    assert live.exists() and other_file.exists()  # a live writer's, and another file's
    assert sorted(p.name for p in path.parent.iterdir()) == sorted([path.name, live.name, other_file.name])


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "table.md"
    path.write_text("old")

    def fail(handle):
        handle.write(b"new, half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["table.md"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_written_files_get_the_permissions_of_the_umask_like_any_new_file(tmp_path, umask):
    import os

    import matplotlib.pyplot as plt

    from peft_motion.data.cache import save_json
    from peft_motion.viz import save_figure

    previous = os.umask(umask)
    try:
        figure = plt.figure()
        written = [save_json(tmp_path / "a.json", {"a": 1}), save_figure(figure, tmp_path / "a.png")]
        plt.close(figure)
        (tmp_path / "plain.txt").write_text("x")
    finally:
        os.umask(previous)
    expected = (tmp_path / "plain.txt").stat().st_mode & 0o777
    assert expected == 0o666 & ~umask
    assert [path.stat().st_mode & 0o777 for path in written] == [expected, expected]
