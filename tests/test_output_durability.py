"""``volmap solve``'s result files are written durably and completed last by summary.json
(app/output.write_results; review 7 OU4, OU5): each file is fsynced under its temporary name
before it is renamed into place, and summary.json, whose presence says the set is whole, is
renamed after every other file; then the folder is fsynced. The durable operations are
recorded as the OS sees them."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app.cli import main

ROOT = Path(__file__).resolve().parents[1]
SEED000 = ROOT / "app" / "examples" / "seed000.csv"


def test_each_result_file_is_fsynced_before_its_rename_and_summary_json_is_last(
        tmp_path: Path, monkeypatch) -> None:
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(src, dst, *args, **kw):
        events.append(("replace", f"{src} -> {dst}"))
        return real_replace(src, dst, *args, **kw)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    out = tmp_path / "solve"
    with pytest.raises(SystemExit) as info:
        main(["solve", str(SEED000), "--out", str(out)])
    assert info.value.code in (0, None)
    renames = [(i, e[1].split(" -> ")) for i, e in enumerate(events) if e[0] == "replace"
               and e[1].split(" -> ")[1].startswith(str(out))]
    names = [Path(dst).name for _, (_, dst) in renames]
    assert set(names) >= {"points.csv", "point_covariance.csv", "stations.csv",
                          "residuals.csv", "summary.json"}
    assert names[-1] == "summary.json"
    for i, (src, dst) in renames:
        synced = [j for j, e in enumerate(events) if e == ("fsync", src)]
        assert synced and synced[0] < i, f"{Path(dst).name} renamed before its data was synced"
    last = renames[-1][0]  # and the folder, after the renames: they survive a power loss
    assert ("fsync", str(out.resolve())) in events[last + 1:]


def test_exported_tables_are_on_the_medium_before_the_command_ends(demo_run, tmp_path: Path,
                                                                   monkeypatch) -> None:
    """``volmap export`` (app/paths.publish_folder): every file is fsynced before its rename
    into -o, and -o after the renames: a USB stick taken out after the command holds them."""
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: events.append(
        ("fsync", os.readlink(f"/proc/self/fd/{fd}"))) or real_fsync(fd))
    monkeypatch.setattr(os, "replace", lambda src, dst, *a, **kw: events.append(
        ("replace", f"{src} -> {dst}")) or real_replace(src, dst, *a, **kw))
    out = tmp_path / "usb"
    with pytest.raises(SystemExit) as info:
        main(["export", str(demo_run(1).out / "map" / "model.json"), "--format", "grid",
              "-o", str(out)])
    assert info.value.code in (0, None)
    renames = [(i, e[1].split(" -> ")) for i, e in enumerate(events) if e[0] == "replace"
               and e[1].split(" -> ")[1].startswith(str(out))]
    assert {Path(dst).name for _, (_, dst) in renames} >= {"grid.csv", "grid.json",
                                                            "README.txt"}
    for i, (src, dst) in renames:
        synced = [j for j, e in enumerate(events) if e == ("fsync", src)]
        assert synced and synced[0] < i, f"{Path(dst).name} renamed before its data was synced"
    assert ("fsync", str(out.resolve())) in events[renames[-1][0] + 1:]
