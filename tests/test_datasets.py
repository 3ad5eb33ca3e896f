"""make datasets: every file the tests read is named with its source and digest, found where it is,
fetched where it is not (the download is the one step CI here cannot run: it is stood in for by
the pinned bytes themselves), and a damaged file is named, never overwritten."""

import shutil

from conftest import DATASETS, ROOT, _datasets_tool

tool = _datasets_tool()


def test_the_datasets_in_use_are_the_pinned_files():
    assert tool.ensure(DATASETS, check_only=True) == []
    entries = tool.sources()
    # every file of the folder is pinned (a new dataset file needs its source written down)
    present = {p.relative_to(DATASETS).as_posix() for p in DATASETS.rglob("*") if p.is_file()
               and not p.name.startswith(".") and p.name != "README.md"}
    assert present == {e["path"] for e in entries}
    for e in entries:
        assert ("in_repository" in e) != ("repo" in e and len(e["commit"]) == 40), e["path"]
        if "in_repository" in e:
            assert tool.sha256(ROOT / e["in_repository"]) == e["sha256"]


def test_a_fresh_folder_is_filled_and_a_damaged_file_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv(tool.ENV, str(tmp_path / "data"))
    assert tool.data_root() == tmp_path / "data"
    asked = []

    def download(url):  # what the pinned URL serves: the bytes whose digest sources.json holds
        asked.append(url)
        entry = next(e for e in tool.sources() if "repo" in e and url == tool.RAW_URL.format(**e))
        return (DATASETS / entry["path"]).read_bytes()

    assert tool.ensure(download=download) == []
    assert len(asked) == sum("repo" in e for e in tool.sources())
    pinned = {e["commit"] for e in tool.sources() if "repo" in e}
    assert all(u.startswith("https://") and u.split("/")[5] in pinned for u in asked)  # .../owner/name/commit/...
    # a second run fetches nothing
    asked.clear()
    assert tool.ensure(download=download) == [] and asked == []
    damaged = tmp_path / "data" / "dji_m2ea_nadir" / "colmap_sparse" / "cameras.bin"
    damaged.write_bytes(b"\0" * 96)
    (problem,) = tool.ensure(download=download)
    assert str(damaged) in problem and "SHA-256 differs" in problem
    assert damaged.read_bytes() == b"\0" * 96  # named, not overwritten
    # a download that serves other bytes is refused before anything is written
    gone = tmp_path / "data" / "radiometric_samples" / "FLIR.jpg"
    gone.unlink()
    (problem,) = [p for p in tool.ensure(download=lambda url: b"not the file") if "FLIR.jpg" in p]
    assert "could not be fetched" in problem and not gone.exists()


def test_the_folder_can_be_anywhere(tmp_path, monkeypatch):
    shutil.copytree(DATASETS, tmp_path / "elsewhere", ignore=shutil.ignore_patterns(".*"))
    monkeypatch.setenv(tool.ENV, str(tmp_path / "elsewhere"))
    assert tool.main(["--check"]) == 0
