"""The Dask backend on a LocalCluster of 2 worker processes on loopback (never any other address):
rows equal to the local driver, warm-up once per worker, a worker killed mid-sweep, resume across
backends (local <-> dask), and the error without dask installed."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from delens import cli
from delens.scenes import scene_path
from delens.sweep import execute_scene, read_output, run_scene
from delens.sweep.scene import parse_scene, to_toml

distributed = pytest.importorskip("distributed")

from delens.sweep import dask as dask_backend  # noqa: E402  (after the importorskip)

#: Worker processes load the kernels this process has loaded (or compiled, cold) first.
#: Slow tier (worker processes started, killed and restarted): `pytest -m "not slow"` leaves it out.
pytestmark = [pytest.mark.usefixtures("warm_kernels"), pytest.mark.slow]

SWEEPS = Path(scene_path("tables")).parent
LOOPBACK = "tcp://127.0.0.1:"

#: 288 designs with varied outcomes: jlim = 20 is below the Gent invariant of the larger
#: prestretches (bad_input rows), high prestretches fail by breakdown, low ones by loss of tension.
GRID = {
    "scene": {"name": "daskgrid"},
    "grid": {
        "prestretch": {"linspace": [2.0, 6.0, 6]},
        "volume": [0.05, 0.16, 0.3],
        "size": {"linspace": [1.6, 4.0, 8]},
        "jlim": [20.0, 120.0],
    },
    "outputs": {"table": True},
}
DESIGNS = 288


def sorted_rows(path) -> pd.DataFrame:
    return read_output(path).sort_values("design_id", kind="stable").reset_index(drop=True)


@pytest.fixture(scope="module")
def cluster(warm_kernels):
    """2 worker processes (nannies restart a killed one), one thread each, loopback only."""
    with distributed.LocalCluster(**dask_backend.local_cluster_options(2)) as local:
        assert local.scheduler_address.startswith(LOOPBACK)
        yield local


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster, set_as_default=False) as connected:
        connected.wait_for_workers(2)
        assert all(address.startswith(LOOPBACK) for address in connected.scheduler_info()["workers"])
        yield connected


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "daskgrid.toml"
    path.write_text(to_toml(GRID))
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scene_file):
    """The grid by the local driver, serial, in one process."""
    out = tmp_path_factory.mktemp("reference") / "daskgrid.parquet"
    frame = sorted_rows(run_scene(scene_file, out, progress=False)["table"])
    assert len(frame) == DESIGNS and frame.design_id.tolist() == list(range(DESIGNS))
    assert {"converged", "bad_input"} <= set(frame.status.astype(str)) and set(frame["mode"].astype(str)) >= {"LT", "EB"}
    return frame


def test_warm_up_once_per_worker_also_for_late_joiners(cluster, client):
    scene = parse_scene(GRID)
    fingerprint = scene.fingerprint()
    plugin = dask_backend.WarmUp(dask_backend.job(scene))
    client.register_plugin(plugin, name="test-warmup")
    try:
        states = client.run(dask_backend.worker_state)
        assert len(states) == 2
        for state in states.values():
            assert state["scenes"] == [fingerprint] and state["failure_kernel_signatures"] >= 1
        # a worker that joins later runs the plugin when it joins, before any task
        cluster.scale(3)
        client.wait_for_workers(3)
        (late,) = set(client.scheduler_info()["workers"]) - set(states)
        assert late.startswith(LOOPBACK)
        state = client.run(dask_backend.worker_state, workers=[late])[late]
        assert state["scenes"] == [fingerprint] and state["failure_kernel_signatures"] >= 1
    finally:
        client.unregister_worker_plugin("test-warmup")
        cluster.scale(2)
        deadline = time.monotonic() + 60
        while len(client.scheduler_info()["workers"]) != 2 and time.monotonic() < deadline:
            time.sleep(0.05)
    assert len(client.scheduler_info()["workers"]) == 2


def test_tables_scene_on_local_1_equals_the_local_driver(tmp_path, capsys):
    """``--scheduler local:N`` end to end: a LocalCluster started for the run and closed after it
    (one worker process: its 15 designs are one chunk; two workers are tested on the module's
    cluster, started with the same options)."""
    local = sorted_rows(run_scene(SWEEPS / "tables.toml", tmp_path / "local.parquet", progress=False)["table"])
    out = tmp_path / "dask.parquet"
    assert cli.main(["sweep", str(SWEEPS / "tables.toml"), "--out", str(out), "--scheduler", "local:1", "--no-progress"]) == 0
    summary = capsys.readouterr().out
    assert "tables: 15 designs (15 computed)" in summary and "1 worker(s), dask" in summary
    pd.testing.assert_frame_equal(sorted_rows(out), local, check_exact=True)


def test_grid_on_the_cluster_equals_the_local_driver(tmp_path, cluster, scene_file, reference):
    out = tmp_path / "dask.parquet"
    report = execute_scene(scene_file, out, progress=False, scheduler=cluster.scheduler_address)
    assert report.mechanism == "dask" and report.computed == DESIGNS
    assert report.chunk_size == dask_backend.chunk_size(DESIGNS) == dask_backend.MIN_CHUNK
    assert report.workers == 2  # both workers computed chunks (5 tasks, at most 2 queued on a worker)
    assert sum(report.status_counts.values()) == DESIGNS
    pd.testing.assert_frame_equal(sorted_rows(out), reference, check_exact=True)
    # and as a dataset with many small chunks
    out = tmp_path / "chunks.parquet"
    report = execute_scene(scene_file, out, progress=False, scheduler=cluster.scheduler_address, chunk_size=7, layout="dataset")
    assert len(list(out.glob("chunk-*.parquet"))) == -(-DESIGNS // 7)
    pd.testing.assert_frame_equal(sorted_rows(out), reference, check_exact=True)


def test_local_run_killed_then_resumed_on_the_cluster(tmp_path, cluster, scene_file, reference, kill_after):
    out = tmp_path / "mixed.parquet"
    partial = tmp_path / "mixed.partial" / "table"
    command = [sys.executable, "-m", "delens", "sweep", str(scene_file), "--out", str(out), "--no-progress"]
    finished = kill_after(command, partial, 3)  # the local default: 32 chunks of 9 designs
    assert 3 <= finished < 32 and not out.exists()
    # no chunk size given: the resume takes the killed run's (9), not the dask default (64)
    report = execute_scene(scene_file, out, progress=False, resume=True, scheduler=cluster.scheduler_address)
    assert report.chunk_size == 9 and report.mechanism == "dask"
    assert report.resumed == 9 * finished and report.computed == DESIGNS - report.resumed
    assert sum(report.status_counts.values()) == DESIGNS
    rows = sorted_rows(out)
    assert rows.design_id.is_unique
    pd.testing.assert_frame_equal(rows, reference, check_exact=True)


def test_cluster_run_killed_then_resumed_locally(tmp_path, cluster, scene_file, reference, kill_after):
    out = tmp_path / "mixed.parquet"
    command = [
        sys.executable,
        "-m",
        "delens",
        "sweep",
        str(scene_file),
        "--out",
        str(out),
        "--no-progress",
        "--scheduler",
        cluster.scheduler_address,
        "--chunk-size",
        "8",
        "--layout",
        "dataset",
    ]
    finished = kill_after(command, out, 3)
    assert 3 <= finished < 36 and not (out / "_common_metadata").exists()
    report = execute_scene(scene_file, out, progress=False, resume=True, layout="dataset")
    assert report.chunk_size == 8 and report.mechanism == "serial"
    assert report.resumed == 8 * finished and report.computed == DESIGNS - report.resumed
    assert sum(report.status_counts.values()) == DESIGNS
    rows = sorted_rows(out)
    assert rows.design_id.is_unique
    pd.testing.assert_frame_equal(rows, reference, check_exact=True)


def chunk_tasks_on_scheduler(client) -> int:
    """Chunk tasks the scheduler holds (waiting, queued, running or with a result in memory)."""

    def count(dask_scheduler) -> int:
        live = ("waiting", "queued", "no-worker", "processing", "memory")
        return sum(1 for key, task in dask_scheduler.tasks.items() if str(key).startswith("delens-chunk-") and task.state in live)

    return client.run_on_scheduler(count)


@pytest.fixture
def in_flight(monkeypatch, client):
    """Spy on the backend (``run_chunks`` as the driver calls it): at every chunk write, how many
    chunks it has taken from the driver's pending chunks and not yet written, and how many chunk
    tasks the scheduler holds. ``stop_after``: raise KeyboardInterrupt (Ctrl-C) once that many
    chunks are written."""
    client.wait_for_workers(2, timeout=120)  # a worker killed by an earlier test is back (its nanny restarts it)
    seen = {"taken": 0, "written": 0, "alive": [], "on_scheduler": [], "stop_after": None}
    real = dask_backend.run_chunks

    def spy(scene, pending, write, update, scheduler, **options):
        def taken():
            for spec in pending:
                seen["taken"] += 1
                yield spec

        def counted_write(chunk, result):
            seen["alive"].append(seen["taken"] - seen["written"])
            seen["on_scheduler"].append(chunk_tasks_on_scheduler(client))
            write(chunk, result)
            seen["written"] += 1
            if seen["written"] == seen["stop_after"]:
                raise KeyboardInterrupt

        return real(scene, taken(), counted_write, update, scheduler, **options)

    monkeypatch.setattr(dask_backend, "run_chunks", spy)
    return seen


def test_at_most_the_in_flight_limit_of_chunks_is_submitted(tmp_path, cluster, client, scene_file, reference, in_flight):
    """72 chunks on 2 single-threaded workers: never more than 3 per thread (6) taken from the
    driver or alive on the scheduler, whatever the order the chunks finish in."""
    limit = dask_backend.in_flight_limit(sum(client.nthreads().values()))
    assert limit == 2 * dask_backend.IN_FLIGHT_PER_THREAD == 6
    out = tmp_path / "window.parquet"
    report = execute_scene(scene_file, out, progress=False, scheduler=cluster.scheduler_address, chunk_size=4, layout="dataset")
    assert report.computed == DESIGNS and in_flight["written"] == in_flight["taken"] == 72
    assert max(in_flight["alive"]) == limit  # the window is used (both workers kept busy), never exceeded
    # at the first write the other 5 tasks are running or hold results (released only once written)
    assert max(in_flight["on_scheduler"]) <= limit and in_flight["on_scheduler"][0] >= limit - 1
    pd.testing.assert_frame_equal(sorted_rows(out), reference, check_exact=True)


def test_a_ten_million_design_grid_starts_at_once_and_stops_on_ctrl_c(tmp_path, cluster, client, in_flight):
    """1e7 designs in 312500 chunks of 32: the first chunk is committed after reading 6 chunks of
    the grid (every chunk at once took minutes before); Ctrl-C then cancels the cluster's tasks and
    keeps the committed chunk for --resume."""
    from delens.sweep import SweepInterrupted

    huge = {
        "scene": {"name": "tenmillion"},
        "grid": {
            "prestretch": {"linspace": [2.0, 6.0, 100]},
            "volume": {"geomspace": [0.02, 0.3, 100]},
            "size": {"linspace": [1.6, 4.0, 1000]},
        },
        "outputs": {"table": True},
    }
    out = tmp_path / "huge.parquet"
    in_flight["stop_after"] = 1
    with pytest.raises(SweepInterrupted, match="interrupted: 1 chunks kept") as caught:
        execute_scene(huge, out, progress=False, scheduler=cluster.scheduler_address, chunk_size=32)
    limit = dask_backend.in_flight_limit(2)
    assert in_flight["written"] == 1 and in_flight["taken"] <= limit and in_flight["alive"] == [in_flight["taken"]]
    assert caught.value.kept == 1 and caught.value.abandoned == in_flight["taken"] - 1
    assert json.loads((out / "_sweep.json").read_text())["chunks"] == 312500
    assert len(list(out.glob("_manifest/chunk-*.json"))) == 1 and len(list(out.glob("chunk-*.parquet"))) == 1
    deadline = time.monotonic() + 30
    while chunk_tasks_on_scheduler(client) and time.monotonic() < deadline:  # cancelled, not left running
        time.sleep(0.05)
    assert chunk_tasks_on_scheduler(client) == 0


def test_worker_killed_mid_sweep(tmp_path, cluster, client, scene_file, reference):
    """SIGKILL one worker process once the first chunk is on disk, when it is running a chunk: the
    scheduler reruns its chunk elsewhere, the nanny restarts it; no row lost, none twice. (With
    lazy submission a worker can be idle for a moment, its few tasks done before the client has
    written their results: the kill waits for it to hold a chunk again.)"""
    out = tmp_path / "fault.parquet"
    pids = client.run(os.getpid)
    victim, pid = min(pids.items())
    seen: dict = {}

    def kill_after_first_chunk():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if list(out.glob("chunk-*.parquet")):
                processing = list(client.processing(workers=[victim]).get(victim, ()))
                if processing:
                    seen["processing"] = processing
                    os.kill(pid, signal.SIGKILL)
                    seen["chunks_at_kill"] = len(list(out.glob("chunk-*.parquet")))
                    return
            time.sleep(0.002)

    killer = threading.Thread(target=kill_after_first_chunk, daemon=True)
    killer.start()
    report = execute_scene(scene_file, out, progress=False, scheduler=cluster.scheduler_address, chunk_size=8, layout="dataset")
    killer.join(timeout=120)
    assert "chunks_at_kill" in seen, "the worker was not killed"
    assert seen["chunks_at_kill"] < 36, "the kill must land mid-sweep"
    assert all(str(key).startswith("delens-chunk-") for key in seen["processing"]), "the killed worker was running a chunk"
    assert victim not in client.scheduler_info()["workers"]  # its process is gone (the nanny starts a new one)
    assert report.computed == DESIGNS and sum(report.status_counts.values()) == DESIGNS
    assert len(list(out.glob("chunk-*.parquet"))) == 36
    rows = sorted_rows(out)
    assert rows.design_id.is_unique and len(rows) == DESIGNS
    pd.testing.assert_frame_equal(rows, reference, check_exact=True)


def test_without_dask_the_flag_says_what_to_install(tmp_path, monkeypatch, capsys):
    tiny = {"scene": {"name": "tiny"}, "grid": {"prestretch": [4.0], "volume": [0.16], "size": [2.76]}}
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` raises ImportError
    with pytest.raises(ImportError, match=r'pip install "delens\[dask\]"'):
        execute_scene(tiny, tmp_path / "x.parquet", progress=False, scheduler="local:2")
    assert not (tmp_path / "x.partial").exists() and not (tmp_path / "x.parquet").exists()
    scene = tmp_path / "tiny.toml"
    scene.write_text(to_toml(tiny))
    assert cli.main(["sweep", str(scene), "--out", str(tmp_path / "y.parquet"), "--scheduler", "local:2", "--no-progress"]) == 2
    assert 'pip install "delens[dask]"' in capsys.readouterr().err
    # the local driver does not need dask
    assert len(read_output(run_scene(tiny, tmp_path / "z.parquet", progress=False)["table"])) == 1


@pytest.mark.parametrize(
    "address",
    ["local:0", "local:x", "local:300", "8786", "http://127.0.0.1:8786", "tcp://127.0.0.1:99999", "tcp://", "missing.json"],
)
def test_bad_scheduler_addresses(tmp_path, address):
    with pytest.raises(ValueError, match="scheduler"):
        execute_scene(GRID, tmp_path / "x.parquet", progress=False, scheduler=address)
    assert not (tmp_path / "x.partial").exists()


def test_scheduler_forms_and_chunk_size():
    assert dask_backend.parse_scheduler("local:2") == ("local", 2)
    assert dask_backend.parse_scheduler("tcp://10.0.0.5:8786") == ("address", "tcp://10.0.0.5:8786")
    assert dask_backend.parse_scheduler("tls://[::1]:8786") == ("address", "tls://[::1]:8786")
    assert dask_backend.chunk_size(15) == 15 and dask_backend.chunk_size(288) == 64
    assert dask_backend.chunk_size(16000) == 500 and dask_backend.chunk_size(10_000_000) == 512
    scene = parse_scene(GRID)
    assert parse_scene(dask_backend._toml(dask_backend.scene_text(scene))).fingerprint() == scene.fingerprint()


def test_a_worker_with_other_solver_code_refuses(tmp_path, cluster, client, monkeypatch):
    scene = parse_scene(GRID)
    stale = dict(dask_backend.job(scene), code="0" * 64)
    with pytest.raises(RuntimeError, match="install the same delens"):
        dask_backend.compute_task(stale, 0, 0, 1)
    monkeypatch.setattr(dask_backend, "job", lambda _scene: stale)
    plugins = lambda: {n for names in client.run(lambda dask_worker: list(dask_worker.plugins)).values() for n in names}
    before = plugins()
    out = tmp_path / "stale.parquet"
    with pytest.raises(RuntimeError, match="install the same delens"):  # from the warm-up, before any task
        execute_scene(GRID, out, progress=False, scheduler=cluster.scheduler_address, layout="dataset")
    assert not list(out.glob("chunk-*.parquet"))
    assert plugins() == before  # the failed warm-up plugin was removed again


def test_a_failing_task_names_its_chunk(cluster):
    scene = parse_scene(GRID)
    written = []
    with pytest.raises(ValueError) as caught:  # designs beyond the grid: unravel_index fails on the worker
        dask_backend.run_chunks(
            scene,
            [(0, 0, 8), (1, DESIGNS, DESIGNS + 8)],
            lambda c, r: written.append(c),
            lambda n: None,
            cluster.scheduler_address,
            retries=1,
        )
    assert any("chunk 1 (designs 288..295)" in note for note in caught.value.__notes__)


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    import socket

    with socket.socket() as probe:  # a loopback port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    import dask

    # Dask's own setting (its default is 30 s: patching CONNECT_TIMEOUT, the fallback, waited 30 s).
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert dask_backend.connect_timeout() == 1.0
        began = time.monotonic()
        with pytest.raises(ValueError, match=f"could not connect to tcp://127.0.0.1:{port}"):
            execute_scene(GRID, tmp_path / "x.parquet", progress=False, scheduler=f"tcp://127.0.0.1:{port}")
    print(f"unreachable scheduler: refused after {time.monotonic() - began:.1f} s (load {os.getloadavg()[0]:.2f})")


def _wait_for_file(path: Path, process, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists():
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)


def test_a_lost_scheduler_is_a_one_line_error(tmp_path, scene_file, reference):
    """Issue 24, item 10: the scheduler of a running sweep dies (SIGKILL): one line, exit 2,
    "rerun with --resume" (was a 30-line FutureCancelledError traceback 31 s after the loss,
    the client waiting on the dead scheduler to unregister its plugin); a local --resume then
    gives the local driver's rows. Dask's connect timeout is 3 s here (its 30 s default is the
    time a client waits to reconnect)."""
    import subprocess

    env = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="3s")
    dask_cli = str(Path(sys.executable).with_name("dask"))
    address_file = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen(
        [dask_cli, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(address_file)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = None
    try:
        _wait_for_file(address_file, scheduler)
        worker = subprocess.Popen(
            [
                dask_cli,
                "worker",
                "--scheduler-file",
                str(address_file),
                "--host",
                "127.0.0.1",
                "--nthreads",
                "1",
                "--no-dashboard",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        out = tmp_path / "lost.parquet"
        command = [sys.executable, "-m", "delens", "sweep", str(scene_file), "--out", str(out), "--no-progress"]
        command += ["--scheduler", str(address_file), "--chunk-size", "8", "--layout", "dataset"]
        sweep = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        while len(list(out.glob("_manifest/chunk-*.json"))) < 1:
            assert sweep.poll() is None, sweep.communicate()[1]
            assert time.monotonic() < deadline
            time.sleep(0.01)
        scheduler.kill()
        lost = time.monotonic()
        _stdout, stderr = sweep.communicate(timeout=120)
        took = time.monotonic() - lost
        print(f"lost scheduler: exit after {took:.1f} s (load {os.getloadavg()[0]:.2f})")
        assert sweep.returncode == 2, stderr
        assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
        assert "the connection was lost" in stderr and "rerun with --resume" in stderr
        assert took < 60  # a hang guard (the measured time is printed)
    finally:
        for process in (worker, scheduler):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait()
    report = execute_scene(scene_file, out, resume=True, progress=False)
    assert report.chunk_size == 8 and report.resumed >= 8
    pd.testing.assert_frame_equal(sorted_rows(out), reference, check_exact=True)


#: The signal tests' grid: 1152 designs in chunks of one, so that the sweep is still running when
#: the signal arrives (288 designs in chunks of 4 finished first on the idle machine).
SIGNAL_GRID = {
    **GRID,
    "scene": {"name": "signalgrid"},
    "grid": {**GRID["grid"], "prestretch": {"linspace": [2.0, 6.0, 12]}, "size": {"linspace": [1.6, 4.0, 16]}},
}
SIGNAL_CHUNK = 1


@pytest.fixture(scope="module")
def signal_scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "signalgrid.toml"
    path.write_text(to_toml(SIGNAL_GRID))
    return path


@pytest.fixture(scope="module")
def signal_reference(tmp_path_factory, signal_scene):
    """The signal tests' grid by the local driver, serial, in one process."""
    out = tmp_path_factory.mktemp("reference") / "signalgrid.parquet"
    frame = sorted_rows(run_scene(signal_scene, out, progress=False)["table"])
    assert len(frame) == 1152
    return frame


def _local_2_sweep_with_two_chunks(scene_file, out):
    """``delens sweep`` on --scheduler local:2 in its own session, once two chunks are committed."""
    import subprocess

    command = [sys.executable, "-m", "delens", "sweep", str(scene_file), "--out", str(out), "--no-progress"]
    command += ["--scheduler", "local:2", "--chunk-size", str(SIGNAL_CHUNK), "--layout", "dataset"]
    sweep = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while len(list(out.glob("_manifest/chunk-*.json"))) < 2:
        assert sweep.poll() is None, sweep.communicate()[1]
        assert time.monotonic() < deadline
        time.sleep(0.01)
    return sweep


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_on_local_2_stops_the_driver_and_its_workers_quietly(tmp_path, signal_scene, signal_reference, presses):
    """Issue 24, item 11: a terminal's Ctrl-C (SIGINT to the whole process group) on
    --scheduler local:2: the workers ignore it (they printed KeyboardInterrupt tracebacks), the
    driver keeps its chunks and exits 130 (the measured time is printed); --resume gives the
    local driver's rows. The driver stops the workers before it closes the cluster (the close
    alone took ~3 s at load 7; 0.3-0.4 s with them stopped). A second Ctrl-C 1 s later stops at
    once (it took 10-13 s: the cluster's close), the workers SIGKILLed."""
    import subprocess

    out = tmp_path / "ctrlc.parquet"
    sweep = _local_2_sweep_with_two_chunks(signal_scene, out)
    sent = time.monotonic()
    os.killpg(sweep.pid, signal.SIGINT)
    if presses == 2:
        time.sleep(1.0)
        os.killpg(sweep.pid, signal.SIGINT)
    _stdout, stderr = sweep.communicate(timeout=120)
    took = time.monotonic() - sent
    print(f"Ctrl-C x{presses} on local:2: exit after {took:.2f} s (load {os.getloadavg()[0]:.2f})")
    assert sweep.returncode == 130, stderr
    if presses == 2:
        assert "interrupted again: stopped at once" in stderr or "chunks kept" in stderr, stderr
        deadline = time.monotonic() + 30
        while subprocess.run(["pgrep", "-s", str(sweep.pid)], capture_output=True).returncode == 0:
            assert time.monotonic() < deadline, "worker processes outlived the driver"
            time.sleep(0.1)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert ("chunks kept" in stderr or "chunks are kept" in stderr) and "rerun with --resume" in stderr
    assert took < 30  # a hang guard (the issue asks ~2 s; the measured time is printed)
    report = execute_scene(signal_scene, out, resume=True, progress=False)
    assert report.chunk_size == SIGNAL_CHUNK and report.resumed >= 2
    pd.testing.assert_frame_equal(sorted_rows(out), signal_reference, check_exact=True)


def test_sigterm_on_local_2_stops_the_workers_keeps_the_chunks_and_leaks_nothing(tmp_path, signal_scene, signal_reference):
    """Issue 24, item 11: SIGTERM to the driver alone (``kill PID``: the workers get no signal)
    on --scheduler local:2: exit 143 with the chunks kept, the worker processes gone with the
    driver, no leaked semaphore; --resume gives the local driver's rows."""
    import subprocess

    out = tmp_path / "term.parquet"
    sweep = _local_2_sweep_with_two_chunks(signal_scene, out)
    sent = time.monotonic()
    sweep.send_signal(signal.SIGTERM)
    _stdout, stderr = sweep.communicate(timeout=120)
    print(f"SIGTERM on local:2: exit after {time.monotonic() - sent:.2f} s (load {os.getloadavg()[0]:.2f})")
    assert sweep.returncode == 143, stderr
    assert "Traceback" not in stderr and "leaked semaphore" not in stderr and "resource_tracker" not in stderr, stderr
    deadline = time.monotonic() + 30
    while subprocess.run(["pgrep", "-s", str(sweep.pid)], capture_output=True).returncode == 0:
        assert time.monotonic() < deadline, "worker processes outlived the driver"
        time.sleep(0.1)
    report = execute_scene(signal_scene, out, resume=True, progress=False)
    assert report.resumed >= 2
    pd.testing.assert_frame_equal(sorted_rows(out), signal_reference, check_exact=True)


@pytest.mark.parametrize(
    "extra",
    [
        {"material": {"name": "vhb4910_arruda_boyce"}},
        {"material": {"model": "mooney_rivlin", "constants": {"c1_pa": 4e4, "c2_pa": 1e4}}},
        {"material": {"name": "paper_vhb4905"}, "device": {"lens_radius_mm": 3.8, "layer_thickness_mm": 0.5}},
        {"outputs": {"table": True, "optics": {"lens_radius_mm": 3.8, "refractive_index": 1.4, "max_strehl": True}}},
    ],
)
def test_the_wire_text_of_a_scene_keeps_its_material_device_and_optics(extra):
    """What a worker parses reproduces the scene's fingerprint (the workers refuse otherwise)."""
    data = {"scene": {"name": "wire"}, "grid": {"prestretch": [2.5, 3.0], "volume": [0.1], "size": [2.0]}, **extra}
    scene = parse_scene(data)
    text = dask_backend.scene_text(scene)
    again = parse_scene(dask_backend._toml(text))
    assert again.fingerprint() == scene.fingerprint()
    assert (again.material is None) == (scene.material is None) and (again.device is None) == (scene.device is None)
