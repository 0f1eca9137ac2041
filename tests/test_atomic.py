"""Folder writes are all-or-nothing: checkpoints and evaluators are written through them."""

from __future__ import annotations

import pytest

from ikmo.utils.atomic import atomic_folder


def test_a_failed_write_keeps_the_old_folder_and_leaves_nothing_behind(tmp_path) -> None:
    target = tmp_path / "ckpt"
    with atomic_folder(target) as tmp:
        (tmp / "a.txt").write_text("old")

    def interrupted_write() -> None:
        with atomic_folder(target) as tmp:
            (tmp / "a.txt").write_text("half")
            raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        interrupted_write()
    assert (target / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt"]


def test_a_finished_write_replaces_the_whole_folder(tmp_path) -> None:
    target = tmp_path / "ckpt"
    with atomic_folder(target) as tmp:
        (tmp / "stale.txt").write_text("x")
    with atomic_folder(target) as tmp:
        (tmp / "new.txt").write_text("y")
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt"]


def test_an_atomic_file_gets_the_mode_a_plain_open_gives_or_keeps_the_old_files(tmp_path) -> None:
    import os

    from ikmo.utils.atomic import write_text_atomic

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    made = tmp_path / "made.txt"
    write_text_atomic(made, "x")
    assert made.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777  # not mkstemp's 0600
    os.chmod(made, 0o640)
    write_text_atomic(made, "y")
    assert made.stat().st_mode & 0o777 == 0o640
