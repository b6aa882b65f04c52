"""Faults the sweep store must survive, each a real one (no mocks): concurrent writers, chunks
overwritten / truncated / byte-flipped / deleted / from another scene, Ctrl-C, a 1e9-design
grid, extreme designs, a full disk, stale temp files, a killed driver's worker processes."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import delens
from delens import cli
from delens.sweep import GridTooLarge, OutputLocked, PartialOutputWarning, execute_scene, read_output, run_scene
from delens.sweep.lock import ForeignFile, StaleLockWarning
from delens.sweep.manifest import ChunkWarning, chunk_index, chunk_name, record_path, verify
from delens.sweep.scene import parse_scene, to_toml
from delens.sweep.store import OWNER_FILE, make_owned, owner_record, remove_owned

#: 24 designs with varied outcomes (bad_input at jlim = 20 for b/B = 4, 6; LT and EB).
MIXED = {
    "scene": {"name": "mixed"},
    "grid": {"prestretch": [2.0, 4.0, 6.0], "volume": [0.05, 0.3], "size": [1.6, 4.0], "jlim": [20.0, 120.0]},
    "failure": {"both_modes": True},
    "outputs": {"table": True},
}
OTHER = dict(MIXED, scene={"name": "other"}, grid=dict(MIXED["grid"], volume=[0.1, 0.2]))
#: 200 designs, a few seconds: long enough to act on a running sweep.
SLOW = {
    "scene": {"name": "slow"},
    "grid": {"prestretch": {"linspace": [2.0, 5.0, 10]}, "volume": [0.1, 0.2], "size": {"linspace": [2.0, 4.0, 10]}},
    "outputs": {"table": True},
}


#: Every test here may start processes: the kernels are loaded (or compiled, cold) here first.
#: Slow tier (worker processes started, killed and restarted): `pytest -m "not slow"` leaves it out.
pytestmark = [pytest.mark.usefixtures("warm_kernels"), pytest.mark.slow]


def sweep_command(scene_file: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "delens", "sweep", str(scene_file), "--out", str(out), "--no-progress", *extra]


def committed(directory: Path) -> int:
    return len(list(directory.glob("_manifest/chunk-*.json")))


def wait_for(condition, process, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert process.poll() is None, process.communicate()[1].decode()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "mixed.parquet"
    return read_output(run_scene(MIXED, out, progress=False)["table"])


@pytest.fixture(scope="module")
def slow_reference(tmp_path_factory):
    """The rows of SLOW by the local driver (serial, in this process), for the runs that act on it."""
    out = tmp_path_factory.mktemp("slow") / "slow.parquet"
    return read_output(run_scene(SLOW, out, progress=False)["table"])


@pytest.fixture
def scene_files(tmp_path):
    files = {}
    for scene in (MIXED, OTHER, SLOW):
        files[scene["scene"]["name"]] = tmp_path / f"{scene['scene']['name']}.toml"
        files[scene["scene"]["name"]].write_text(to_toml(scene))
    return files


# ---------------------------------------------------------------------------------------------
# One writer per output.


def test_a_second_writer_is_refused_and_the_first_finishes_intact(tmp_path, scene_files, slow_reference, capsys):
    long_file = scene_files["slow"]
    out = tmp_path / "shared.parquet"
    first = subprocess.Popen(
        sweep_command(long_file, out, "--workers", "1", "--chunk-size", "2", "--layout", "dataset"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for(lambda: committed(out) >= 1, first)
        for second in (long_file, scene_files["other"]):  # the same scene, and another one
            for resume, overwrite in ((False, False), (True, False), (False, True)):
                with pytest.raises(OutputLocked, match=rf"being written by another sweep, pid {first.pid} on host .*lock file"):
                    execute_scene(second, out, progress=False, resume=resume, overwrite=overwrite, layout="dataset")
        # the CLI says so in one line, exit 2
        assert cli.main(["sweep", str(scene_files["other"]), "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "being written by another sweep" in err and len(err.strip().splitlines()) == 1
        assert first.poll() is None, "the first run must still be running"
    finally:
        _stdout, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr.decode()
    pd.testing.assert_frame_equal(read_output(out), slow_reference, check_exact=True)
    assert not (tmp_path / ".shared.delens-lock").exists()


def test_stale_lock_is_explained_and_taken_over(tmp_path):
    out = tmp_path / "m.parquet"
    stale = {"delens": "sweep-lock", "pid": 2**22 + 12345, "host": "gone-host", "started": 0, "scene": "mixed"}
    (tmp_path / ".m.delens-lock").write_text(json.dumps(stale))
    with pytest.warns(StaleLockWarning, match=r"stale lock of pid 4206649 on host gone-host .*taking it over"):
        report = execute_scene(MIXED, out, progress=False)
    assert report.computed == 24 and not (tmp_path / ".m.delens-lock").exists()


def test_existing_results_are_never_deleted_without_overwrite(tmp_path, reference):
    out = tmp_path / "m.parquet"
    run_scene(MIXED, out, progress=False)
    before = out.read_bytes()
    report = execute_scene(MIXED, out, progress=False)  # the same scene again: nothing to do
    assert report.notes == ["already complete"] and report.computed == 0 and out.read_bytes() == before
    with pytest.raises(ValueError, match="finished sweep of another scene .*--overwrite"):
        run_scene(OTHER, out, progress=False)
    with pytest.raises(ValueError, match="finished sweep of another scene"):
        run_scene(OTHER, out, progress=False, resume=True)  # a resume with a changed grid too
    assert out.read_bytes() == before
    run_scene(OTHER, out, progress=False, overwrite=True)
    assert read_output(out).volume.unique().tolist() == [0.1, 0.2]
    # an unfinished run is kept: a fresh start is refused, naming --resume
    partial = tmp_path / "p.partial" / "table"
    run_scene(MIXED, tmp_path / "p.parquet", progress=False, chunk_size=6)
    (tmp_path / "p.parquet").unlink()
    remove_owned(tmp_path / "p.partial")
    make_owned(tmp_path / "p.partial", owner_record("killed", {}))
    make_owned(partial, owner_record("killed", {}))
    (partial / "chunk-00000.parquet").write_bytes(b"rows of a killed run")
    with pytest.raises(ValueError, match=r"unfinished or earlier sweep \(1 chunk file\(s\)\); rerun with --resume"):
        run_scene(MIXED, tmp_path / "p.parquet", progress=False)
    assert (partial / "chunk-00000.parquet").exists()
    # an unfinished dataset where a file-layout run would write its file: refused, then continued in its layout
    dataset = tmp_path / "d.parquet"
    run_scene(MIXED, dataset, progress=False, layout="dataset", chunk_size=6)
    state = json.loads((dataset / "_sweep.json").read_text())
    (dataset / "_sweep.json").write_text(json.dumps(dict(state, complete=False)))
    with pytest.raises(ValueError, match="holds an unfinished dataset-layout sweep; rerun with --resume"):
        run_scene(MIXED, dataset, progress=False, layout="file")
    report = execute_scene(MIXED, dataset, progress=False, layout="file", resume=True)
    assert report.computed == 0 and report.resumed == 24 and dataset.is_dir()
    pd.testing.assert_frame_equal(read_output(dataset), reference, check_exact=True)
    # something that is not a delens output is never touched, even with overwrite
    mine = tmp_path / "mine.parquet"
    mine.write_text("my notes")
    with pytest.raises(ValueError, match="not a delens sweep output"):
        run_scene(MIXED, mine, progress=False, overwrite=True)
    assert mine.read_text() == "my notes"


# ---------------------------------------------------------------------------------------------
# Never touch what is not ours (issue 24, items 1-3).


def one_line_error(capsys, argv: list[str]) -> str:
    """Run ``delens ARGV``; assert exit 2 with one line on stderr, no traceback; return it."""
    assert cli.main([*argv, "--no-progress"]) == 2, argv
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_a_users_work_directory_is_never_written_or_deleted(tmp_path, scene_files, reference, capsys):
    """Item 1: a directory X/data.partial/ of the user's (no ownership marker) beside --out
    X/data.parquet is refused by a plain run, --overwrite and --resume, with one line naming it,
    and left as it was; so is a dataset directory that is not ours."""
    work = tmp_path / "data.partial"
    (work / "figures").mkdir(parents=True)
    (work / "notes.txt").write_text("my notes")
    (work / "figures" / "fig.png").write_text("my own file")
    out = tmp_path / "data.parquet"
    for flags in ([], ["--overwrite"], ["--resume"]):
        err = one_line_error(capsys, ["sweep", str(scene_files["mixed"]), "--out", str(out), *flags])
        assert f"{work} exists and was not made by delens" in err, err
    assert (work / "notes.txt").read_text() == "my notes" and (work / "figures" / "fig.png").read_text() == "my own file"
    assert sorted(p.name for p in work.rglob("*")) == ["fig.png", "figures", "notes.txt"] and not out.exists()
    # a dataset directory of the user's
    mine = tmp_path / "mine.parquet"
    mine.mkdir()
    (mine / "part-0.parquet").write_text("mine")
    for flags in ([], ["--overwrite"], ["--resume"]):
        err = one_line_error(capsys, ["sweep", str(scene_files["mixed"]), "--out", str(mine), "--layout", "dataset", *flags])
        assert f"{mine} exists and was not made by delens" in err, err
    assert [p.name for p in mine.iterdir()] == ["part-0.parquet"]
    # delens's own directories carry the marker with the run id, and are removed when merged
    report = execute_scene(MIXED, tmp_path / "ok.parquet", progress=False, layout="dataset", chunk_size=6)
    marker = json.loads((report.paths["table"] / OWNER_FILE).read_text())
    assert marker["delens"] == "sweep-directory" and len(marker["run_id"]) == 32
    assert json.loads((report.paths["table"] / "_sweep.json").read_text())["run_id"] == marker["run_id"]
    pd.testing.assert_frame_equal(read_output(report.paths["table"]), reference, check_exact=True)


def test_a_file_the_user_put_in_our_work_directory_is_kept(tmp_path, reference):
    """Item 1: the work directory is ours, but a file in it is not: the merge leaves it (and the
    directory holding it), with a warning; --overwrite refuses to delete it."""
    from delens.sweep.manifest import StrayFileWarning

    scene_file = tmp_path / "mixed.toml"
    scene_file.write_text(to_toml(MIXED))
    out = tmp_path / "m.parquet"
    work = tmp_path / "m.partial"
    make_owned(work, owner_record("earlier", {}))
    (work / "keep.txt").write_text("mine")
    with pytest.warns(StrayFileWarning, match=r"m.partial: left in place, it holds files delens did not write .*keep.txt"):
        execute_scene(scene_file, out, progress=False, chunk_size=6)
    assert (work / "keep.txt").read_text() == "mine" and not (work / "table").exists()
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)
    with pytest.raises(ForeignFile, match=r"m.partial holds files delens did not write .*keep.txt.*refusing to delete"):
        execute_scene(scene_file, out, progress=False, chunk_size=6, overwrite=True)
    assert (work / "keep.txt").read_text() == "mine"


def test_a_users_lock_file_is_never_truncated_or_deleted(tmp_path, scene_files, reference, capsys):
    """Item 2: poetry.lock beside poetry.parquet is not delens's lock (that is .poetry.delens-lock);
    a file at .poetry.delens-lock without the delens marker is refused, kept as it was."""
    out = tmp_path / "poetry.parquet"
    (tmp_path / "poetry.lock").write_text("[[package]]\nname = 'numpy'\n")
    report = execute_scene(scene_files["mixed"], out, progress=False)
    assert (tmp_path / "poetry.lock").read_text() == "[[package]]\nname = 'numpy'\n"
    pd.testing.assert_frame_equal(read_output(report.paths["table"]), reference, check_exact=True)
    foreign = tmp_path / ".other.delens-lock"
    foreign.write_text("not a lock of delens")
    err = one_line_error(capsys, ["sweep", str(scene_files["mixed"]), "--out", str(tmp_path / "other.parquet")])
    assert f"{foreign} exists and is not a delens lock file" in err
    assert foreign.read_text() == "not a lock of delens" and not (tmp_path / "other.parquet").exists()


TWO_OUTPUTS = dict(SLOW, scene={"name": "two"}, outputs={"table": True, "curves": {"points": 3}})


def test_every_path_a_run_writes_is_locked(tmp_path, slow_reference):
    """Item 3: a run writing a.parquet + a_curves.parquet locks both: a run of another scene
    with --out a_curves.parquet is refused while it runs (and a.parquet's own run after it is
    not disturbed); the first run's outputs equal a clean run's."""
    scene_file = tmp_path / "two.toml"
    scene_file.write_text(to_toml(TWO_OUTPUTS))
    out = tmp_path / "a.parquet"
    first = subprocess.Popen(
        sweep_command(scene_file, out, "--workers", "1", "--chunk-size", "2"), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        wait_for(lambda: committed(tmp_path / "a.partial" / "table") >= 1, first)
        for target in ("a_curves.parquet", "a.parquet"):
            with pytest.raises(OutputLocked, match=rf"out: .*{target} is being written by another sweep, pid {first.pid}"):
                execute_scene(MIXED, tmp_path / target, progress=False)
        with pytest.raises(OutputLocked, match=rf"a_curves.parquet is being written by another sweep, pid {first.pid}"):
            execute_scene(MIXED, tmp_path / "a_curves.parquet", progress=False, overwrite=True)
        assert first.poll() is None, "the first run must still be running"
    finally:
        _stdout, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr.decode()
    assert not list(tmp_path.glob(".*.delens-lock"))
    pd.testing.assert_frame_equal(read_output(out), slow_reference, check_exact=True)
    clean = run_scene(TWO_OUTPUTS, tmp_path / "clean" / "a.parquet", progress=False)
    pd.testing.assert_frame_equal(read_output(tmp_path / "a_curves.parquet"), read_output(clean["curves"]), check_exact=True)


def test_locks_are_taken_in_one_order_and_released_when_one_is_refused(tmp_path):
    """Item 3: OutputLocks sorts the lock files (no deadlock between two runs) and releases the
    ones it took when a later one is held by another process."""
    from delens.sweep.lock import OutputLock, OutputLocks, lock_file

    paths = [tmp_path / "b_curves.parquet", tmp_path / "b.parquet", tmp_path / "a.parquet"]
    locks = OutputLocks(paths, "s")
    assert [lock.path.name for lock in locks.locks] == [".a.delens-lock", ".b.delens-lock", ".b_curves.delens-lock"]
    assert lock_file(tmp_path / "b.partial") == tmp_path / ".b.partial.delens-lock"
    code = (
        "import sys, time; from delens.sweep.lock import OutputLock; "
        f"lock = OutputLock({str(tmp_path / '.b_curves.delens-lock')!r}, 'holder').acquire(); print('held', flush=True); time.sleep(60)"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputLocked, match=rf"b_curves.parquet is being written by another sweep, pid {holder.pid}"):
            locks.acquire()
        assert not (tmp_path / ".a.delens-lock").exists() and not (tmp_path / ".b.delens-lock").exists()
        OutputLock(tmp_path / ".a.delens-lock", "s").acquire().release()  # free again
    finally:
        holder.kill()
        holder.wait()


# ---------------------------------------------------------------------------------------------
# Chunks that are not what their manifest says.


def flip_bytes(path: Path) -> None:
    """Flip 8 bytes in the middle of the data page of a float column (the footer stays readable)."""
    import pyarrow.parquet as pq

    metadata = pq.ParquetFile(path).metadata
    names = [metadata.schema.column(i).name for i in range(metadata.num_columns)]
    column = metadata.row_group(0).column(names.index("voltage"))
    middle = column.data_page_offset + column.total_compressed_size // 2
    data = bytearray(path.read_bytes())
    data[middle : middle + 8] = bytes(b ^ 0xFF for b in data[middle : middle + 8])
    path.write_bytes(bytes(data))


def flip_column_bytes(path: Path, column_name: str) -> None:
    """Flip 8 bytes in the middle of the data page of column ``column_name`` (the footer stays readable)."""
    import pyarrow.parquet as pq

    metadata = pq.ParquetFile(path).metadata
    names = [metadata.schema.column(i).name for i in range(metadata.num_columns)]
    column = metadata.row_group(0).column(names.index(column_name))
    middle = column.data_page_offset + column.total_compressed_size // 2
    data = bytearray(path.read_bytes())
    data[middle : middle + 8] = bytes(b ^ 0xFF for b in data[middle : middle + 8])
    path.write_bytes(bytes(data))


def test_stray_parquet_files_in_a_dataset_are_never_read(tmp_path, reference):
    """Item 4: copies of a chunk under other names inside a dataset directory are not results:
    read_output reads exactly the manifest's chunk files; a rerun warns about them, keeps them."""
    from delens.sweep.manifest import StrayFileWarning

    out = tmp_path / "m.parquet"
    run_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset")
    shutil.copy(out / chunk_name(2), out / "chunk-00002 (copy).parquet")
    shutil.copy(out / chunk_name(2), out / "chunk-2.parquet")
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)
    pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)
    with pytest.warns(StrayFileWarning) as caught:
        report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset")
    messages = sorted(str(w.message) for w in caught)
    assert len(messages) == 2 and all("not a file of this sweep; ignored (never read)" in m for m in messages)
    assert "chunk-00002 (copy).parquet" in messages[0] and "chunk-2.parquet" in messages[1]
    assert report.computed == 0 and sum(report.status_counts.values()) == 24
    assert (out / "chunk-2.parquet").exists() and (out / "chunk-00002 (copy).parquet").exists()
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)


def test_a_flipped_bit_in_a_merged_file_is_found(tmp_path, reference, capsys, scene_files):
    """Item 5: a merged (file-layout) output has a manifest record with its SHA-256: a flipped
    byte in rho0_over_a's data page is refused by a rerun and by read_output(verify=True),
    naming the file; --overwrite recomputes the clean rows."""
    out = tmp_path / "m.parquet"
    run_scene(scene_files["mixed"], out, progress=False)
    record = json.loads((tmp_path / ".m.parquet.delens-manifest").read_text())
    assert record["sha256"] == __import__("hashlib").sha256(out.read_bytes()).hexdigest() and record["rows"] == 24
    pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)
    flip_column_bytes(out, "rho0_over_a")
    with pytest.raises(ValueError, match=r"m.parquet failed verification: .*m.parquet: its bytes differ from the SHA-256"):
        read_output(out, verify=True)
    for flags in ([], ["--resume"]):
        err = one_line_error(capsys, ["sweep", str(scene_files["mixed"]), "--out", str(out), *flags])
        assert f"{out}: its bytes differ from the SHA-256 of its manifest record" in err and "--overwrite" in err
    execute_scene(scene_files["mixed"], out, progress=False, overwrite=True)
    pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)


def test_a_chunk_and_its_record_both_forged_are_found(tmp_path, reference):
    """Item 6: chunk 1 copied over chunk 2 with chunk 1's hash written into record 2 passes the
    checksum but not the chunk index in the file; a file relabelled as chunk 2 fails on its
    design ids; the summary's counts come from the verified files, not the records."""
    import hashlib

    import pyarrow.parquet as pq

    out = tmp_path / "m.parquet"
    clean = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset")

    def forge(chunk: int, content: bytes) -> None:
        (out / chunk_name(chunk)).write_bytes(content)
        record = json.loads(record_path(out, chunk).read_text())
        record["outputs"]["table"].update(sha256=hashlib.sha256(content).hexdigest(), bytes=len(content))
        record_path(out, chunk).write_text(json.dumps(record))

    forge(2, (out / chunk_name(1)).read_bytes())
    with pytest.warns(ChunkWarning, match=r"chunk-00002.parquet: holds the rows of chunk 1 \(a misplaced copy\), not chunk 2"):
        with pytest.raises(ValueError, match="holds the rows of chunk 1"):
            read_output(out, verify=True)
        report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset")
    assert report.computed == 4 and report.status_counts == clean.status_counts
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)
    # chunk 1's rows labelled chunk 2 in the file's metadata: its design ids give it away
    table = pq.read_table(out / chunk_name(1))
    embedded = json.loads(table.schema.metadata[b"delens_chunk"])
    relabelled = table.replace_schema_metadata(
        {**table.schema.metadata, b"delens_chunk": json.dumps(dict(embedded, chunk=2)).encode()}
    )
    pq.write_table(relabelled, tmp_path / "forged.parquet")
    forge(2, (tmp_path / "forged.parquet").read_bytes())
    with pytest.warns(ChunkWarning, match=r"chunk-00002.parquet: holds designs 4..7, not chunk 2's 8..11"):
        report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset")
    assert report.computed == 4 and report.status_counts == clean.status_counts
    # a record whose counts lie: the counts are read from the files
    record = json.loads(record_path(out, 3).read_text())
    record_path(out, 3).write_text(json.dumps(dict(record, status_counts={"converged": 1000})))
    (out / "_sweep.json").write_text((out / "_sweep.json").read_text().replace('"complete": true', '"complete": false'))
    report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset", resume=True)
    assert report.computed == 0 and report.status_counts == clean.status_counts
    pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)


@pytest.mark.parametrize("damage", ["deleted", "garbled"])
def test_a_dataset_without_its_sweep_json_is_resumed(tmp_path, reference, damage):
    """Item 7: a deleted or garbled _sweep.json beside 24 valid chunks: the directory is ours
    (its marker), so a plain run names --resume, and --resume rebuilds _sweep.json from the
    scene, keeps every chunk and recomputes none."""
    out = tmp_path / "m.parquet"
    run_scene(MIXED, out, progress=False, chunk_size=1, layout="dataset")
    if damage == "deleted":
        (out / "_sweep.json").unlink()
    else:
        (out / "_sweep.json").write_bytes(b'{"fingerprint": "\x00\xff')
    with pytest.raises(
        ValueError, match=r"m.parquet holds an unfinished or earlier sweep \(24 chunk file\(s\)\); rerun with --resume"
    ):
        execute_scene(MIXED, out, progress=False, layout="dataset")
    with pytest.raises(ValueError, match="unfinished"):
        read_output(out)
    report = execute_scene(MIXED, out, progress=False, layout="dataset", resume=True)
    assert report.computed == 0 and report.resumed == 24 and report.chunk_size == 1
    assert any("_sweep.json: missing or unreadable; rebuilt from the scene" in note for note in report.notes)
    pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)


def test_a_kill_at_every_unlink_of_the_final_cleanup_is_resumable(tmp_path, reference, monkeypatch):
    """Item 7: the merged files are in place, then the run dies while removing <stem>.partial
    (here: at each of its unlinks in turn); a plain rerun and a resume finish the cleanup and
    say "already complete", the rows those of a clean run."""
    from delens.sweep import driver

    real_remove = driver.remove_owned
    real_unlink = Path.unlink

    def killed_at(step):
        calls = []

        def unlink(self, missing_ok=False):
            calls.append(self)
            if len(calls) == step:
                raise KeyboardInterrupt("killed during the cleanup")
            return real_unlink(self, missing_ok=missing_ok)

        def remove(directory, strict=True):
            monkeypatch.setattr(Path, "unlink", unlink)
            try:
                return real_remove(directory, strict)
            finally:
                monkeypatch.setattr(Path, "unlink", real_unlink)

        return remove, calls

    step = 1
    while True:
        out = tmp_path / f"k{step}" / "m.parquet"
        remove, calls = killed_at(step)
        monkeypatch.setattr(driver, "remove_owned", remove)
        try:
            execute_scene(MIXED, out, progress=False, chunk_size=6)
            interrupted = False
        except KeyboardInterrupt:
            interrupted = True
        monkeypatch.setattr(driver, "remove_owned", real_remove)
        if not interrupted:
            break  # past the last unlink
        assert (out.parent / "m.partial").exists()
        flags = {"resume": True} if step % 2 else {}
        report = execute_scene(MIXED, out, progress=False, chunk_size=6, **flags)
        assert report.notes[0] == "already complete" and report.computed == 0, (step, report.notes)
        assert not (out.parent / "m.partial").exists()
        pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)
        step += 1
    assert step - 1 >= 7, f"only {step - 1} unlinks in the cleanup"  # 4 chunks, _sweep.json, 2 markers (records: os.unlink)


def test_corrupt_chunks_are_found_named_and_recomputed(tmp_path, reference):
    out = tmp_path / "m.parquet"
    run_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset")  # 6 chunks
    other = tmp_path / "o.parquet"
    run_scene(OTHER, other, progress=False, chunk_size=4, layout="dataset")
    shutil.copy(out / chunk_name(1), out / chunk_name(3))  # a chunk copied over another
    with open(out / chunk_name(2), "r+b") as handle:  # truncated
        handle.truncate(os.path.getsize(out / chunk_name(2)) // 2)
    flip_bytes(out / chunk_name(4))  # bytes flipped in a data page
    (out / chunk_name(5)).unlink()  # deleted
    shutil.copy(other / chunk_name(0), out / chunk_name(0))  # a chunk of another scene
    # a chunk and its record both copied over another: the record names the wrong chunk
    with pytest.warns(ChunkWarning) as caught:
        report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset", resume=True)
    messages = sorted(str(w.message) for w in caught)
    assert len(messages) == 5 and report.computed == 20 and report.resumed == 4
    assert any(chunk_name(0) in m and "written by another scene (other)" in m for m in messages)
    assert any(chunk_name(2) in m and "not a readable Parquet file (truncated or corrupt)" in m for m in messages)
    assert any(chunk_name(3) in m and "holds the rows of chunk 1 (a misplaced copy)" in m for m in messages)
    assert any(chunk_name(4) in m and "checksum" in m for m in messages)
    assert any(chunk_name(5) in m and "missing" in m for m in messages)
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)
    # the record copied with its chunk
    shutil.copy(out / chunk_name(1), out / chunk_name(3))
    shutil.copy(record_path(out, 1), record_path(out, 3))
    with pytest.warns(ChunkWarning, match=r"records chunk 1 \(designs 4..8\), not chunk 3"):
        report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset", resume=True)
    assert report.computed == 4
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)
    # a clean resume verifies every chunk and recomputes nothing
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = execute_scene(MIXED, out, progress=False, chunk_size=4, layout="dataset", resume=True)
    assert report.computed == 0 and report.resumed == 24


def test_corrupt_chunk_of_a_killed_file_layout_run_with_two_outputs(tmp_path, kill_after):
    """100 designs with curves in 10 chunks of 10, killed after 3 are committed."""
    grid = dict(SLOW["grid"], size={"linspace": [2.0, 4.0, 5]})
    scene = dict(SLOW, grid=grid, outputs={"table": True, "curves": {"points": 3}})
    scene_file = tmp_path / "two.toml"
    scene_file.write_text(to_toml(scene))
    out = tmp_path / "two.parquet"
    work = tmp_path / "two.partial"
    # the records of the last output are written last: 3 there means 3 committed chunks
    kill_after(sweep_command(scene_file, out, "--workers", "1", "--chunk-size", "10"), work / "curves", 3)
    assert not out.exists()
    with pytest.raises(ValueError, match="unfinished.*allow_partial=True"):
        read_output(out)
    with pytest.warns(PartialOutputWarning):
        partial = read_output(out, allow_partial=True)
    assert len(partial) >= 30 and partial.design_id.is_unique
    flip_bytes(work / "curves" / chunk_name(1))  # a later output's chunk: found before anything is written
    (work / "table" / f".{chunk_name(7)}.99999.tmp").write_bytes(b"left by a kill")
    (tmp_path / f".{out.name}.99999.tmp").write_bytes(b"left by a kill")
    with pytest.warns(ChunkWarning, match=r"curves/chunk-00001.parquet: its bytes differ"):
        report = execute_scene(scene_file, out, progress=False, resume=True)
    assert report.chunk_size == 10 and report.resumed >= 20  # chunks 0 and 2 at least kept, 1 recomputed
    assert not list(tmp_path.glob(".*.tmp")) and not work.exists()
    clean = run_scene(scene, tmp_path / "clean.parquet", progress=False)
    for key in ("table", "curves"):
        pd.testing.assert_frame_equal(read_output(report.paths[key]), read_output(clean[key]), check_exact=True)


def test_chunk_numbers_beyond_five_digits():
    assert chunk_name(123456) == "chunk-123456.parquet" and chunk_index("chunk-123456.parquet") == 123456
    assert chunk_index("chunk-00042.parquet") == 42 and chunk_index("chunk-1.json") is None


def test_verify_reads_six_digit_chunks(tmp_path):
    """A record of chunk 100000 is found and checked as chunk 100000 (it was misread before)."""
    directory = tmp_path / "d"
    (directory / "_manifest").mkdir(parents=True)
    import hashlib

    import pyarrow as pa
    import pyarrow.parquet as pq

    embedded = {b"delens_chunk": json.dumps({"chunk": 100000, "status_counts": {"converged": 1}}).encode()}
    table = pa.table({"design_id": pa.array([100000], pa.int64()), "status": ["converged"]}).replace_schema_metadata(embedded)
    pq.write_table(table, directory / chunk_name(100000))
    content = (directory / chunk_name(100000)).read_bytes()
    expected = {"fingerprint": "f", "code": "c", "chunk_size": 1, "designs": 100001, "chunks": 100001}
    record = {"scene_fingerprint": "f", "code_fingerprint": "c", "chunk": 100000, "start": 100000, "stop": 100001}
    record["outputs"] = {"table": {"bytes": len(content), "sha256": hashlib.sha256(content).hexdigest()}}
    record_path(directory, 100000).write_text(json.dumps(record))
    finished, problems = verify({"table": directory}, expected)
    assert list(finished) == [100000] and problems == []


# ---------------------------------------------------------------------------------------------
# One design never stops a sweep.

EXTREME = {
    "scene": {"name": "extreme"},
    "grid": {
        "prestretch": [4.0, 1.4e154],
        "volume": [0.16, 1e-6, 1e300],
        "size": [2.76, 1e20, 1e50],
        "jlim": [120.0, math.inf],
    },
    "outputs": {"table": True},
}


def test_extreme_designs_are_rows_with_named_statuses(tmp_path):
    report = execute_scene(EXTREME, tmp_path / "x.parquet", progress=False, chunk_size=6)
    frame = read_output(report.paths["table"])
    assert len(frame) == 36 and frame.design_id.tolist() == list(range(36))
    status = frame.status.astype(str)
    huge = frame.prestretch == 1.4e154
    assert (status[huge] == "bad_input").all()
    assert frame.reason[huge].str.startswith("prestretch (b/B) must be in (1, 100]").all()
    volume = (frame.volume == 1e300) & ~huge
    assert (status[volume] == "bad_input").all() and frame.reason[volume].str.startswith("volume (v/a^3) must be in").all()
    # B/A = 1e20, or 1e50 with v/a^3 = 1e-6, once raised ZeroDivisionError inside the compiled
    # solver; with numba's numpy error model they now end with a named status, never "converged"
    extreme = ((frame["size"] == 1e20) | ((frame["size"] == 1e50) & (frame.volume == 1e-6))) & ~huge & ~volume
    assert extreme.any()
    assert (~status[extreme].isin(["converged", "error"])).all(), status[extreme].value_counts()
    assert frame.voltage[extreme].isna().all()
    assert frame.reason[~status.isin(["bad_input", "error"])].isna().all()
    # the designs beside them (same chunks) are what the API gives (to the Newton tolerance: the
    # sweep warm-starts along its innermost axis, the API solves cold)
    for row in frame[(frame["size"] == 2.76) & ~huge & ~volume].itertuples():
        limit = delens.failure_limit(delens.Design(prestretch=row.prestretch, volume=row.volume, size=row.size, jlim=row.jlim))
        close = abs(row.voltage - limit.voltage) <= 1e-9 * abs(limit.voltage)
        assert row.status == limit.status and (close or math.isnan(limit.voltage))


def test_an_all_bad_input_sweep_exits_non_zero(tmp_path, capsys):
    scene = tmp_path / "bad.toml"
    scene.write_text(
        to_toml({"scene": {"name": "bad"}, "grid": {"prestretch": [4.0, 6.0], "volume": [0.1], "size": [2.0], "jlim": [10.0]}})
    )
    assert cli.main(["sweep", str(scene), "--out", str(tmp_path / "bad.parquet"), "--no-progress"]) == 1
    captured = capsys.readouterr()
    assert "no design of the grid could be computed (bad_input 2)" in captured.err
    assert "not converged: bad_input 2" in captured.out
    frame = read_output(tmp_path / "bad.parquet")
    assert frame.reason.str.startswith("jlim must be in").all()


def test_design_refuses_non_numbers_and_overflowing_values():
    for value in ("4", True, np.array([2.0, 3.0]), None, [4.0]):
        with pytest.raises(ValueError, match="prestretch must be a real number"):
            delens.Design(prestretch=value, volume=0.16, size=2.76)
    assert delens.Design(prestretch=np.float64(4.0), volume=np.int64(1), size=np.float32(2.5)).prestretch == 4.0
    for field, value, message in (
        ("prestretch", 1.34e154, r"prestretch \(b/B\) must be in \(1, 100\]"),
        ("volume", 1e300, r"volume \(v/a\^3\) must be in \(0, 100\]"),
        ("size", 1e80, r"size \(B/A\) must be in \(1, 1000\]"),
        ("breakdown_field", 1e78, "breakdown_field must be in"),
    ):
        arguments = {"prestretch": 4.0, "volume": 0.16, "size": 2.76, field: value}
        with pytest.raises(ValueError, match=message):
            delens.Design(**arguments)


# ---------------------------------------------------------------------------------------------
# Ctrl-C, huge grids.


def interrupted(sizes: int) -> dict:
    """12 x 4 x ``sizes`` designs for the Ctrl-C tests."""
    grid = {"prestretch": {"linspace": [2.0, 6.0, 12]}, "volume": [0.05, 0.1, 0.2, 0.3], "size": {"linspace": [1.6, 4.0, sizes]}}
    return {"scene": {"name": "ctrlc"}, "grid": grid, "outputs": {"table": True}}


#: ``(scene, chunk size, chunks)`` per interrupt. The 1 s interrupt (counted from the lock, before
#: the kernels load) must land mid-sweep: 4800 designs, 192 chunks of 25, 2.6 s on 2 threads at the
#: fastest rate measured (1829 designs/s, idle; 1920 designs were once done within the second). The
#: 30 % one is triggered by the committed chunks, whatever the speed: 1920 designs suffice.
INTERRUPTS = {"1 s": (interrupted(100), 25, 192), "30 %": (interrupted(40), 20, 96)}


@pytest.mark.parametrize("when, layout", [("1 s", "dataset"), ("30 %", "file")])
def test_ctrl_c_keeps_the_finished_chunks(tmp_path, when, layout):
    scene_file = tmp_path / "ctrlc.toml"
    scene, chunk_size, chunks = INTERRUPTS[when]
    scene_file.write_text(to_toml(scene))
    out = tmp_path / "ctrlc.parquet"
    chunks_dir = out if layout == "dataset" else tmp_path / "ctrlc.partial" / "table"
    command = sweep_command(scene_file, out, "--workers", "2", "--chunk-size", str(chunk_size), "--layout", layout)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if when == "1 s":
        wait_for(lambda: (tmp_path / ".ctrlc.delens-lock").exists(), process)
        time.sleep(1.0)
    else:
        wait_for(lambda: committed(chunks_dir) >= 0.3 * chunks, process)
    sent = time.monotonic()
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    took = time.monotonic() - sent
    print(f"SIGINT at {when}: exit after {took:.2f} s (load average {os.getloadavg()[0]:.2f})")
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "chunks kept" in stderr and "rerun with --resume" in stderr
    assert took < 30  # a hang guard (the measured time is printed), not a benchmark
    kept = committed(chunks_dir)
    assert 0 <= kept < chunks and f"interrupted: {kept} chunks kept" in stderr  # at 1 s on a busy machine: maybe none yet
    assert not (tmp_path / ".ctrlc.delens-lock").exists()
    with pytest.raises(ValueError, match="unfinished"):
        read_output(out)
    # resume, asking for the other layout: the run's own layout is kept (and said)
    other = "file" if layout == "dataset" else "dataset"
    report = execute_scene(scene_file, out, workers=2, resume=True, progress=False, layout=other)
    designs = chunk_size * chunks
    assert parse_scene(scene).size == designs
    assert report.resumed == chunk_size * kept and report.computed == designs - report.resumed
    assert any(f"layout {layout}" in note for note in report.notes)
    rows = read_output(out)
    assert rows.design_id.tolist() == list(range(designs)) and sum(report.status_counts.values()) == designs


def rss_mb(pid: int) -> float:
    """Resident memory of a process and its children, MB (from /proc)."""
    total = 0.0
    for process in (pid, *children(pid)):
        try:
            for line in (Path("/proc") / str(process) / "status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) / 1024
        except (OSError, IndexError, ValueError):
            continue
    return total


def test_a_billion_design_grid_asks_then_starts_with_bounded_memory(tmp_path, monkeypatch):
    huge = {
        "scene": {"name": "huge"},
        "grid": {
            "prestretch": {"linspace": [2.0, 6.0, 1000]},
            "volume": {"geomspace": [0.02, 0.3, 1000]},
            "size": {"linspace": [1.6, 4.0, 1000]},
        },
        "outputs": {"table": True},
    }
    from delens.sweep import driver

    real_estimate = driver.estimate_seconds
    # the refusal here from a 0.1 s sample (the run below prints the 1 s one)
    monkeypatch.setattr(driver, "estimate_seconds", lambda scene, workers: real_estimate(scene, workers, budget=0.1))
    with pytest.raises(GridTooLarge, match=r"1e\+09 designs .*estimated time .* pass --yes"):
        execute_scene(huge, tmp_path / "no.parquet", progress=False)
    assert not list(tmp_path.iterdir())
    scene_file = tmp_path / "huge.toml"
    scene_file.write_text(to_toml(huge))
    out = tmp_path / "huge.parquet"
    began = time.monotonic()
    # chunks of 16 designs: the first is committed at once, and 62.5 million chunks are pending
    command = sweep_command(scene_file, out, "--yes", "--workers", "2", "--chunk-size", "16")
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: committed(out) >= 1, process)
    started = time.monotonic() - began
    peak = rss_mb(process.pid)
    for _ in range(20):  # a second more of running: memory stays flat
        time.sleep(0.05)
        peak = max(peak, rss_mb(process.pid))
    process.send_signal(signal.SIGINT)
    _stdout, stderr = process.communicate(timeout=60)
    print(f"1e9 designs: first chunk after {started:.1f} s, peak RSS {peak:.0f} MB (load {os.getloadavg()[0]:.2f})")
    assert process.returncode == 130 and "chunks kept" in stderr and "estimated time" in stderr
    assert peak < 1000, f"{peak:.0f} MB"
    assert json.loads((out / "_sweep.json").read_text())["chunks"] == 62_500_000


def test_a_grid_whose_size_overflows_int64_is_refused_first(tmp_path, capsys):
    """Item 8: four axes of 65 536 values are 2**64 designs: the size is a Python integer (it
    wrapped to 0 in int64, skipped the --yes check and crashed with an IndexError), refused
    with or without --yes before anything is timed or written."""
    axis = {"linspace": [2.0, 6.0, 65536]}
    scene = {
        "scene": {"name": "wide"},
        "grid": {"prestretch": axis, "volume": {"linspace": [0.02, 0.3, 65536]}, "size": {"linspace": [1.6, 4.0, 65536]}},
        "outputs": {"table": True},
    }
    scene["grid"]["jlim"] = {"linspace": [200.0, 300.0, 65536]}
    assert parse_scene(scene).size == 2**64
    for yes in (False, True):
        with pytest.raises(GridTooLarge, match=r"18446744073709551616 designs.*design ids are int64"):
            execute_scene(scene, tmp_path / "wide.parquet", progress=False, yes=yes)
    assert not list(tmp_path.iterdir())
    scene_file = tmp_path / "wide.toml"
    scene_file.write_text(to_toml(scene))
    err = one_line_error(capsys, ["sweep", str(scene_file), "--out", str(tmp_path / "w.parquet"), "--yes"])
    assert "design ids are int64" in err and sorted(p.name for p in tmp_path.iterdir()) == ["wide.toml"]


@pytest.mark.parametrize("n", [10**8, 10**9])
def test_a_long_axis_is_never_built(tmp_path, n, monkeypatch):
    """Item 9: linspace with n = 1e8 (1e9) was built in memory (2.5 GB, 18 s) before the size
    check refused it: now the axis is a lazy range, the refusal comes with less than 50 MB
    allocated, and a chunk's values are numpy's to the bit."""
    import tracemalloc

    from delens.sweep import driver
    from delens.sweep.scene import RangeAxis

    real_estimate = driver.estimate_seconds
    monkeypatch.setattr(driver, "estimate_seconds", lambda scene, workers: real_estimate(scene, workers, budget=0.1))
    scene = {
        "scene": {"name": "long"},
        "grid": {"prestretch": {"linspace": [2.0, 6.0, n]}, "volume": 0.1, "size": 2.0},
        "outputs": {"table": True},
    }
    tracemalloc.start()
    try:
        parsed = parse_scene(scene)
        with pytest.raises(GridTooLarge, match="pass --yes"):
            execute_scene(scene, tmp_path / "long.parquet", progress=False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    print(f"n = {n:.0e}: peak traced allocation {peak / 1e6:.1f} MB")
    assert isinstance(parsed.axes["prestretch"], RangeAxis) and parsed.size == n
    assert peak < 50e6, f"{peak / 1e6:.0f} MB allocated"
    assert len(parsed.fingerprint()) == 64 and not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "kind, start, stop", [("linspace", 2.0, 6.0), ("linspace", 0.3, 0.02), ("geomspace", 0.02, 0.3), ("geomspace", 1e3, 1.1)]
)
def test_lazy_ranges_are_numpys_values_to_the_bit(kind, start, stop):
    """Item 9: a RangeAxis at any indices (chunks of any alignment) equals numpy's whole array."""
    from delens.sweep.scene import LAZY_AXIS, RangeAxis

    n = LAZY_AXIS + 12345
    full = np.linspace(start, stop, n) if kind == "linspace" else np.geomspace(start, stop, n)
    axis = RangeAxis(kind, start, stop, n)
    assert np.array_equal(np.asarray(axis), full)
    for begin, end in ((0, 7), (3, 515), (n - 513, n), (n // 2 - 1, n // 2 + 100)):
        assert np.array_equal(axis.at(np.arange(begin, end)), full[begin:end]), (begin, end)
    picks = np.random.default_rng(1).integers(0, n, 1000)
    assert np.array_equal(axis.at(picks), full[picks]) and axis[n - 1] == stop and axis[0] == start
    scene = {"scene": {"name": "lazy"}, "grid": {"prestretch": 4.0, "volume": {kind: [start, stop, n]}, "size": 2.0}}
    if kind == "linspace" and stop < start:
        scene["grid"]["volume"] = {kind: [start, stop, n]}
    parsed = parse_scene(scene)
    assert parsed.size == n and np.array_equal(parsed.axis_values("volume", picks), full[picks])
    too_dense = {"scene": {"name": "dense"}, "grid": {"prestretch": 4.0, "volume": {kind: [0.1, 0.1 + 1e-12, n]}, "size": 2.0}}
    with pytest.raises(ValueError, match=r"\[grid\] volume: values must be distinct"):
        parse_scene(too_dense)


@pytest.mark.parametrize(
    "solver, message",
    [
        ({"grading": [1]}, r"\[solver\] grading: must be a number, got \[1\]"),
        ({"tolerance": [1e-9]}, r"\[solver\] tolerance: must be a number, got \[1e-09\]"),
        ({"steps": "20"}, r"\[solver\] steps: must be an integer, got '20'"),
        ({"steps": 1000000}, r"\[solver\] steps: steps = 1000000 with actuator_steps = 32 cost 3000064 .* allows 8 iterations"),
        (
            {"actuator_steps": 600000, "max_iterations": 20},
            r"\[solver\] max_refinement: refined 64 times the mesh is 1280/2457600000 steps, above 2147483647",
        ),
    ],
)
def test_bad_solver_settings_are_one_line_errors_up_front(tmp_path, capsys, solver, message):
    """Item 10: a list where a number belongs was a TypeError traceback; steps = 1000000 was
    accepted and every design ended work_limit after 42 s; both are refused before any work."""
    scene_file = tmp_path / "bad.toml"
    scene_file.write_text(to_toml(dict(MIXED, solver=solver)))
    with pytest.raises(ValueError, match=message):
        parse_scene(dict(MIXED, solver=solver))
    err = one_line_error(capsys, ["sweep", str(scene_file), "--out", str(tmp_path / "bad.parquet")])
    assert f"scene file {scene_file}: [solver]" in err and not (tmp_path / "bad.parquet").exists()


# ---------------------------------------------------------------------------------------------
# Disks, paths, processes.


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs (needs root); skipped where it cannot be mounted."""
    mount = tmp_path / f"disk-{uuid.uuid4().hex[:6]}"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_disk_full_is_one_line_and_resumable(small_disk, tmp_path, slow_reference, capsys):
    scene_file = tmp_path / "slow.toml"
    scene_file.write_text(to_toml(SLOW))
    out = small_disk / "slow.parquet"
    code = cli.main(["sweep", str(scene_file), "--out", str(out), "--chunk-size", "1", "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "disk full (No space left on device)" in err and "rerun with --resume" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    work = small_disk / "slow.partial" / "table"
    kept = committed(work)
    assert 0 < kept < 200 and not list(work.glob(".*.tmp")) and not out.exists()
    finished, problems = verify({"table": work}, json.loads((work / "_sweep.json").read_text()))
    assert len(finished) == kept and problems == []
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    report = execute_scene(scene_file, out, resume=True, progress=False)
    assert report.resumed == kept
    pd.testing.assert_frame_equal(read_output(out), slow_reference, check_exact=True)


def fill(disk: Path, free_pages: int) -> Path:
    """Fill a tmpfs up, then free ``free_pages`` pages of 4 KiB."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        while os.write(fd, b"\0" * 4096) == 4096:
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    size = filler.stat().st_size // 4096 * 4096
    os.truncate(filler, max(0, size - free_pages * 4096))
    return filler


@pytest.mark.parametrize("layout", ["dataset", "file"])
def test_disk_full_in_the_first_moments_is_resumable(small_disk, tmp_path, reference, capsys, layout):
    """Item 7: the disk fills while the run makes its lock, its directories, their markers and
    _sweep.json (1 to 5 pages free): every start ends with a one-line error or finishes, and
    --resume after freeing space gives the clean rows (a directory without _sweep.json was stuck)."""
    scene_file = tmp_path / "mixed.toml"
    scene_file.write_text(to_toml(MIXED))
    seen = set()
    for free in range(1, 6):
        out = small_disk / f"f{free}" / "m.parquet"
        out.parent.mkdir()
        filler = fill(small_disk, free)
        code = cli.main(["sweep", str(scene_file), "--out", str(out), "--layout", layout, "--chunk-size", "6", "--no-progress"])
        err = capsys.readouterr().err
        assert code in (0, 2) and "Traceback" not in err, err
        if code == 2:
            assert "disk full" in err and len(err.strip().splitlines()) == 1, err
            seen.add(sorted(p.name for p in out.parent.rglob("*") if not p.name.startswith(".delens-owner")).__repr__())
        filler.unlink()
        report = execute_scene(scene_file, out, resume=True, progress=False, layout=layout, chunk_size=6)
        assert report.designs == 24
        pd.testing.assert_frame_equal(read_output(out, verify=True), reference, check_exact=True)
    print(f"states left by a full disk ({layout}): {sorted(seen)}")
    assert seen, "the disk never filled during the start"


def test_a_changed_scene_is_refused_naming_what_differs(tmp_path):
    """Item 12: the refusal names the axes and settings that differ, not only two fingerprints."""
    out = tmp_path / "m.parquet"
    run_scene(MIXED, out, progress=False)
    with pytest.raises(ValueError, match=r"another scene \(scene mixed: \[grid\] volume: \[0.05, 0.3\] -> \[0.1, 0.2\]\)"):
        run_scene(OTHER, out, progress=False)
    dataset = tmp_path / "d.parquet"
    run_scene(MIXED, dataset, progress=False, layout="dataset", chunk_size=6)
    (dataset / "_sweep.json").write_text((dataset / "_sweep.json").read_text().replace('"complete": true', '"complete": false'))
    changed = dict(MIXED, solver={"steps": 16}, failure={"both_modes": False})
    with pytest.raises(
        ValueError, match=r"its scene differs: \[solver\] steps: 20 -> 16; \[failure\] both_modes: True -> False\)"
    ):
        run_scene(changed, dataset, progress=False, layout="dataset", chunk_size=6, resume=True)


@pytest.fixture
def read_only_disk(tmp_path):
    """A tmpfs to write outputs on, then remounted read-only (needs root); skipped where it cannot be mounted."""
    mount = tmp_path / f"ro-{uuid.uuid4().hex[:6]}"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_finished_output_is_verified_on_read_only_media(read_only_disk, reference, capsys):
    """Item 12: read_output(verify=True) and delens sweep --check OUT verify a finished store
    (dataset and merged file) on a read-only mount and write nothing; a damaged one fails --check."""
    dataset, merged, damaged = (read_only_disk / name for name in ("d.parquet", "f.parquet", "x.parquet"))
    run_scene(MIXED, dataset, progress=False, layout="dataset", chunk_size=6)
    run_scene(MIXED, merged, progress=False)
    run_scene(MIXED, damaged, progress=False, layout="dataset", chunk_size=6)
    flip_column_bytes(damaged / chunk_name(2), "voltage")
    subprocess.run(["mount", "-o", "remount,ro", str(read_only_disk)], check=True)
    before = sorted((str(p), p.stat().st_mtime_ns) for p in read_only_disk.rglob("*"))
    for path in (dataset, merged):
        pd.testing.assert_frame_equal(read_output(path, verify=True), reference, check_exact=True)
        assert cli.main(["sweep", "--check", str(path)]) == 0
        out = capsys.readouterr().out
        assert "24 designs" in out and ("4 of 4 chunks verified" in out or "merged file, verified" in out), out
    assert cli.main(["sweep", "--check", str(damaged)]) == 1
    out = capsys.readouterr().out
    assert "3 of 4 chunks verified" in out and f"problem: {damaged / chunk_name(2)}: its bytes differ" in out, out
    with pytest.raises(ValueError, match="chunk-00002.parquet: its bytes differ"):
        read_output(damaged, verify=True)
    assert sorted((str(p), p.stat().st_mtime_ns) for p in read_only_disk.rglob("*")) == before


def test_path_errors_are_one_line(tmp_path, capsys, scene_files):
    (tmp_path / "file").write_text("x")
    cases = [
        (["sweep", str(scene_files["mixed"]), "--out", str(tmp_path / "file" / "x.parquet")], "file is not a directory"),
        (["sweep", str(tmp_path / "missing.toml")], "not found"),
        (["sweep", str(scene_files["mixed"]), "--workers", "zero"], "workers must be"),
    ]
    readonly = tmp_path / "ro"
    readonly.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(readonly)], capture_output=True).returncode == 0:
        cases.append((["sweep", str(scene_files["mixed"]), "--out", str(readonly / "x.parquet")], "Read-only file system"))
    try:
        for argv, message in cases:
            assert cli.main([*argv, "--no-progress"]) == 2, argv
            err = capsys.readouterr().err
            assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    finally:
        subprocess.run(["umount", "-l", str(readonly)], check=False, capture_output=True)


def children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    found.add(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    return found


def alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_process_workers_exit_when_the_driver_is_killed(tmp_path, scene_files):
    out = tmp_path / "p.parquet"
    command = sweep_command(scene_files["slow"], out, "--workers", "2", "--mechanism", "process", "--chunk-size", "2")
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for(lambda: committed(tmp_path / "p.partial" / "table") >= 1, process)
    workers = children(process.pid)
    assert len(workers) >= 2  # the two workers (and the resource tracker)
    process.kill()  # the driver only, not its process group
    process.wait()
    deadline = time.monotonic() + 30
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(p) for p in workers), "worker processes outlived the driver"


def worker_processes(pid: int) -> set[int]:
    """The process-pool workers of a driver (its spawned children, not the resource tracker)."""
    found = set()
    for child in children(pid):
        try:
            command = (Path("/proc") / str(child) / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "spawn_main" in command and "resource_tracker" not in command:
            found.add(child)
    return found


def test_a_dead_process_worker_is_retried(tmp_path, scene_files, slow_reference):
    """Item 10: one process worker SIGKILLed mid-sweep broke the pool (BrokenProcessPool
    traceback): the chunks in flight are retried once on a new pool and the run completes
    with the clean rows."""
    out = tmp_path / "p.parquet"
    command = sweep_command(scene_files["slow"], out, "--workers", "2", "--mechanism", "process", "--chunk-size", "4")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: committed(tmp_path / "p.partial" / "table") >= 1 and worker_processes(process.pid), process)
    os.kill(min(worker_processes(process.pid)), signal.SIGKILL)
    _stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0 and "Traceback" not in stderr, stderr
    pd.testing.assert_frame_equal(read_output(out), slow_reference, check_exact=True)


def test_process_workers_that_keep_dying_are_a_one_line_error(tmp_path, scene_files, slow_reference):
    """Item 10: every worker killed as it appears: the chunk is retried once, then one line
    (exit 2) names it with the resume hint; --resume then gives the clean rows."""
    out = tmp_path / "p.parquet"
    command = sweep_command(scene_files["slow"], out, "--workers", "2", "--mechanism", "process", "--chunk-size", "4")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = 0
    while process.poll() is None:
        for worker in worker_processes(process.pid):
            try:
                os.kill(worker, signal.SIGKILL)
                killed += 1
            except ProcessLookupError:
                pass
        time.sleep(0.01)
    _stdout, stderr = process.communicate(timeout=60)
    print(f"killed {killed} workers")
    assert process.returncode == 2 and "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert "a worker process died twice while computing chunk" in stderr and "rerun with --resume" in stderr
    report = execute_scene(scene_files["slow"], out, resume=True, progress=False, chunk_size=4)
    assert report.designs == 200
    pd.testing.assert_frame_equal(read_output(out), slow_reference, check_exact=True)


@pytest.mark.parametrize("mechanism", ["thread", "process"])
def test_sigterm_is_handled_like_ctrl_c(tmp_path, scene_files, slow_reference, mechanism):
    """Item 11: SIGTERM keeps the finished chunks, releases the locks, leaks no semaphore and
    exits 143; --resume gives the clean rows."""
    out = tmp_path / "t.parquet"
    command = sweep_command(scene_files["slow"], out, "--workers", "2", "--mechanism", mechanism, "--chunk-size", "2")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: committed(tmp_path / "t.partial" / "table") >= 1, process)
    sent = time.monotonic()
    process.send_signal(signal.SIGTERM)
    _stdout, stderr = process.communicate(timeout=60)
    print(f"SIGTERM ({mechanism}): exit after {time.monotonic() - sent:.2f} s")
    assert process.returncode == 143, stderr
    assert "chunks kept" in stderr and "rerun with --resume" in stderr and "Traceback" not in stderr
    assert "leaked semaphore" not in stderr and "resource_tracker" not in stderr, stderr
    assert not list(tmp_path.glob(".*.delens-lock"))
    execute_scene(scene_files["slow"], out, resume=True, progress=False)
    pd.testing.assert_frame_equal(read_output(out), slow_reference, check_exact=True)


def test_cli_workers_auto_and_summary(tmp_path, capsys, scene_files):
    assert cli.main(["sweep", str(scene_files["mixed"]), "--out", str(tmp_path / "a.parquet"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    cores = len(os.sched_getaffinity(0))
    assert f"{cores} worker(s)" in out or cores == 1
    assert "mixed: 24 designs (24 computed); converged " in out and "first failure by mode: " in out
    assert "bad_input 8" in out and "designs/s" in out and "points" not in out
    assert (
        cli.main(["sweep", str(scene_files["mixed"]), "--out", str(tmp_path / "b.parquet"), "--workers", "-1", "--no-progress"])
        == 0
    )
    assert f"{cores} worker(s)" in capsys.readouterr().out or cores == 1
    assert parse_scene(MIXED).size == 24


def test_a_design_that_raises_is_one_error_row(tmp_path, monkeypatch):
    """The isolation path: no kernel raises for valid input any more, so the fault is injected
    (design 3's solve raises), and only that design's row says so; the others are as computed."""
    from delens.sweep import chunk as sweep_chunk
    from delens.sweep import isolate

    scene = {"scene": {"name": "raise"}, "grid": {"prestretch": [3.0, 4.0], "volume": [0.1, 0.2], "size": [2.0, 3.0]}}
    clean = read_output(execute_scene(scene, tmp_path / "clean.parquet", progress=False, chunk_size=4).paths["table"])
    real = sweep_chunk.compute_chunk

    def faulty(scene_, chunk, start, stop, parallel=False):
        if start <= 3 < stop:
            raise ZeroDivisionError("float division by zero (injected)")
        return real(scene_, chunk, start, stop, parallel=parallel)

    monkeypatch.setattr(isolate, "compute_chunk", faulty)
    report = execute_scene(scene, tmp_path / "faulty.parquet", progress=False, chunk_size=4)
    frame = read_output(report.paths["table"])
    status = frame.status.astype(str)
    assert status.tolist() == ["error" if i == 3 else s for i, s in enumerate(clean.status.astype(str))]
    assert frame.reason[3].startswith("ZeroDivisionError") and frame.voltage.isna()[3]
    others = frame.index != 3
    assert np.array_equal(frame.voltage[others], clean.voltage[others], equal_nan=True)
    assert report.status_counts["error"] == 1
