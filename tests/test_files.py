"""masac.files.atomic_write, the one writer of every file masac makes: the old file or the
complete new one, never a part, and no temporary file left behind."""

from __future__ import annotations

import os

import pytest
from masac.errors import InvalidValueError
from masac.files import atomic_write, write_csv_atomic, write_text_atomic


class Crash(Exception):
    pass


def _half_written(tmp):
    tmp.write_bytes(b"half of the new")
    raise Crash("the writer failed half way")


@pytest.mark.parametrize("error", [Crash, KeyboardInterrupt])
def test_a_crash_while_writing_leaves_the_old_file_and_no_temporary_file(tmp_path, error):
    path = tmp_path / "table.csv"
    path.write_text("the old table\n")

    def writer(tmp):
        assert tmp.parent == tmp_path and tmp.suffix == ".csv" and tmp != path
        tmp.write_bytes(b"half of the new")
        raise error("stop")

    with pytest.raises(error):
        atomic_write(path, writer)
    assert path.read_text() == "the old table\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


def test_a_figure_that_fails_to_draw_leaves_the_old_png(tmp_path):
    from masac import plots

    path = tmp_path / "rmse.png"
    path.write_bytes(b"the old picture")
    fig, ax = plots.subplots()
    ax.plot([0, 1], [0, 1])
    fig.savefig = lambda tmp, **kwargs: _half_written(tmp)
    with pytest.raises(Crash):
        plots.save_figure(fig, path)
    assert path.read_bytes() == b"the old picture"
    assert [p.name for p in tmp_path.iterdir()] == ["rmse.png"]


def test_text_bytes_and_csv_are_written_whole_with_plain_permissions(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    text = write_text_atomic(tmp_path / "a" / "b.md", "± 0.01 rad\n")  # folders made, UTF-8
    assert text.read_bytes() == "± 0.01 rad\n".encode()
    assert (text.stat().st_mode & 0o777) == 0o666 & ~umask  # as open() makes them, not mkstemp's 0600
    assert atomic_write(tmp_path / "c.bin", b"\x00\x01").read_bytes() == b"\x00\x01"
    rows = [{"step": 1, "rmse": 0.5}, {"step": 2, "alpha": 0.1}]
    csv = write_csv_atomic(tmp_path / "log.csv", rows)
    assert csv.read_bytes() == b"step,rmse,alpha\r\n1,0.5,\r\n2,,0.1\r\n"
    write_csv_atomic(csv, [{"step": 3}])  # replaces the earlier file
    assert csv.read_text() == "step\n3\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "c.bin", "log.csv"]


def test_content_that_is_neither_text_bytes_nor_a_writer_is_named(tmp_path):
    with pytest.raises(InvalidValueError, match="content: expected text, bytes or a function"):
        atomic_write(tmp_path / "x", 42)
    assert list(tmp_path.iterdir()) == []


def test_a_model_save_that_fails_leaves_the_old_model(tmp_path, monkeypatch):
    """MASAC.save writes through atomic_write: a save that fails half way (here torch.save
    raising after writing some bytes) leaves the previous model file whole and no temporary."""
    import torch
    from masac.agents import MASAC
    from masac.envs import AgileEyeBatchEnv

    model = MASAC(AgileEyeBatchEnv(1, seed=0), seed=0, precision="fp32")
    path = model.save(tmp_path / "model.pt")
    before = path.read_bytes()

    def broken(obj, f, *args, **kwargs):
        with open(f, "wb") as handle:
            handle.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        model.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pt"]
