"""Output files are written atomically: whole or not at all, with the process's usual permissions."""

import os
import stat

import pytest

from thermal_twin.thermal_addon.io import outputs


def test_atomic_path_writes_whole_files_with_the_umask_permissions(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(os, "umask", lambda *a: calls.append(a) or 0o022)  # nobody may change it
    target = tmp_path / "report.json"
    with outputs.atomic_path(target) as tmp:
        assert not tmp.exists()  # writers that back up an existing file make no backup
        assert tmp.parent != tmp_path and tmp.parent.parent == tmp_path
        tmp.write_text("new")
        assert not target.exists()
    assert target.read_text() == "new"
    assert calls == []
    monkeypatch.undo()
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_a_failed_write_leaves_the_old_file_and_nothing_else(tmp_path):
    target = tmp_path / "temperature.exr"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with outputs.atomic_path(target) as tmp:
            tmp.write_text("half")
            (tmp.parent / (tmp.name + "1")).write_text("a writer's backup")
            raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["temperature.exr"]
