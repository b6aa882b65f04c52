"""The Dask backend of the sweep driver: the local driver's chunks as tasks on a dask.distributed cluster.

``execute_scene(scene, out, scheduler=ADDRESS)`` (CLI: ``delens sweep SCENE --scheduler ADDRESS``)
runs the same chunks ``(chunk, start, stop)`` as the local driver, one Dask task each, and writes
every result on the client with the local driver's atomic ``write``: the files, the manifest and
``--resume`` are the same whatever computed a chunk, so local and cluster runs mix into one
dataset. ``ADDRESS`` is

* ``tcp://HOST:PORT`` (or ``tls://``, ``ws://``, ``wss://``, ``ucx://``): a running scheduler;
* ``PATH.json``: a scheduler file (``dask scheduler --scheduler-file PATH.json``);
* ``local:N``: a :class:`distributed.LocalCluster` of N worker processes (one thread each), on
  the loopback interface only, started for the run and closed after it.

Across the wire go plain data only (:func:`job`): the scene as canonical TOML text (built from
:meth:`delens.sweep.scene.Scene.spec`, checked by its fingerprint on the worker), the delens version,
the solver-code fingerprint (:func:`delens.sweep.code_fingerprint`; a worker with other code
refuses the work) and the chunk indices; back come the chunk's Arrow tables and status counts.
Jitted functions never travel. Each worker loads the numba kernels once, when it joins:
:class:`WarmUp` is a worker plugin that computes one design (numba loads the kernels from its
on-disk cache, or compiles them once per worker if there is none), and the scheduler gives it to
workers that join later too (a restarted worker, a new batch job).

A worker that dies takes its running task with it; the scheduler reruns that task elsewhere
(``distributed.scheduler.allowed-failures`` deaths per task, default 3). A task that raises is
retried :data:`RETRIES` times. Each chunk is written once, when its result first arrives.

Submission is lazy, like the local driver's: at most :func:`in_flight_limit` chunk tasks exist
at a time (:data:`IN_FLIGHT_PER_THREAD` per worker thread of the cluster, looked up again every
:data:`WINDOW_REFRESH` s as workers join or leave), and the next is submitted as a result is
written. So a grid of any size starts at once, the client and the scheduler hold a bounded
number of tasks and results, and Ctrl-C cancels only those (the local driver's ``--resume``
message follows).

Chunks: :func:`chunk_size` is the local default (:func:`delens.sweep.default_chunk_size`) but at
least :data:`MIN_CHUNK` designs, so that a task is worth >= ~100 ms of kernel time (2-5 ms a
failure-limited design) against Dask's ~1 ms per task. On W workers pick ``chunk_size`` between
~7 W (the client receives and writes every chunk, ~5 ms each: keep it under ~50 chunks/s) and
N / (4 W) (enough tasks to balance). ``--workers`` is ignored: the cluster has its workers.
Dask is optional: ``pip install "delens[dask]"``; without it only this backend is unavailable
(:class:`DaskUnavailable`).
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import re
import time
import uuid
from concurrent.futures import CancelledError
from contextlib import contextmanager
from pathlib import Path

import delens

try:  # the plugin base class; without dask this module still imports (and says what to install)
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - exercised by simulating the ImportError in the tests
    _WorkerPlugin = object

#: Designs per task at least (~100 ms of work at 2-5 ms a design; Dask costs ~1 ms a task).
MIN_CHUNK = 64
#: Retries of a task that raised (a dead worker's tasks are rerun by the scheduler anyway).
RETRIES = 2
#: Chunk tasks in flight per worker thread (lazy submission: one running, two queued, so a worker
#: never waits for the client between tasks; the client and the scheduler hold at most this many).
IN_FLIGHT_PER_THREAD = 3
#: Seconds between two looks at the cluster's worker threads (the in-flight limit follows them).
WINDOW_REFRESH = 1.0
#: Seconds to wait for a remote scheduler to answer (and to reconnect to it), unless Dask's
#: ``distributed.comm.timeouts.connect`` says otherwise.
CONNECT_TIMEOUT = 30
INSTALL = 'pip install "delens[dask]"'
_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(r"^(?P<scheme>[a-z]+)://(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+)(?::(?P<port>\d+))?$")
_FORMS = "'local:N' (N in [1, 256]), 'tcp://HOST:PORT' (a running scheduler) or a scheduler file PATH.json"


class SchedulerLost(ValueError):
    """The connection to the scheduler was lost mid-run (a ValueError: one line, exit 2)."""


def connect_timeout() -> float:
    """Dask's ``distributed.comm.timeouts.connect`` in seconds (:data:`CONNECT_TIMEOUT` if unset)."""
    import dask
    from dask.utils import parse_timedelta

    value = dask.config.get("distributed.comm.timeouts.connect", None)
    return float(parse_timedelta(value, "s")) if value is not None else float(CONNECT_TIMEOUT)


class DaskUnavailable(ImportError, ValueError):
    """dask.distributed is not installed (a ValueError too, so the CLI prints it without a traceback)."""


def require_distributed():
    """The ``distributed`` module, or :class:`DaskUnavailable` saying what to install."""
    try:
        import distributed
    except ImportError as error:
        raise DaskUnavailable(
            f"the Dask backend (--scheduler) needs dask.distributed, which is not installed ({error}); install it with: {INSTALL}"
        ) from None
    return distributed


def parse_scheduler(address) -> tuple[str, object]:
    """``("local", N)``, ``("address", "tcp://...")`` or ``("file", Path)``; ValueError naming the forms."""
    if not isinstance(address, (str, Path)):
        raise ValueError(f"scheduler must be {_FORMS}, got {address!r}")
    text = str(address).strip()
    if text.startswith("local:"):
        count = text[len("local:") :]
        if not count.isdigit() or not (1 <= int(count) <= 256):
            raise ValueError(f"scheduler local:N needs N, the number of worker processes, in [1, 256], got {text!r}")
        return "local", int(count)
    if text.endswith(".json") and "://" not in text:
        path = Path(text)
        if not path.is_file():
            raise ValueError(f"scheduler file {path} does not exist (scheduler must be {_FORMS})")
        return "file", path
    match = _ADDRESS.match(text)
    if match is None or match["scheme"] not in _SCHEMES:
        raise ValueError(f"scheduler must be {_FORMS} (schemes: {', '.join(_SCHEMES)}), got {text!r}")
    if match["port"] is not None and not (1 <= int(match["port"]) <= 65535):
        raise ValueError(f"scheduler port must be in [1, 65535], got {text!r}")
    return "address", text


def check_scheduler(address) -> None:
    """Fail early, before any file is touched: a bad address (ValueError) or no dask (DaskUnavailable)."""
    parse_scheduler(address)
    require_distributed()


def chunk_size(designs: int) -> int:
    """Designs per task: the local default, but at least :data:`MIN_CHUNK` (a function of the count only)."""
    from delens.sweep.chunk import default_chunk_size

    return int(max(default_chunk_size(designs), min(designs, MIN_CHUNK), 1))


def scene_text(scene) -> str:
    """Canonical TOML of what a scene computes (its :meth:`~delens.sweep.scene.Scene.spec`): plain data for the wire."""
    from dataclasses import asdict

    from delens.sweep.scene import AXES, axis_spec, material_spec, parse_scene, to_toml

    outputs: dict = {"table": scene.table}
    if scene.curves is not None:
        outputs["curves"] = asdict(scene.curves)
    if scene.profiles is not None:
        key = "voltages" if scene.profiles.voltages is not None else "fractions"
        outputs["profiles"] = {key: list(scene.profiles.values)}
    if scene.creep is not None:
        outputs["creep"] = {k: list(v) if isinstance(v, tuple) else v for k, v in scene.creep.spec().items()}
    if scene.optics is not None:
        outputs["optics"] = {k: v for k, v in scene.optics.spec().items() if v is not None}
    # with a material the jlim axis is the material's (a scene may not give it)
    axes = [a for a in AXES if not (a == "jlim" and scene.material is not None)]
    data = {
        "scene": {"name": scene.name},
        "grid": {a: axis_spec(scene.axes[a]) for a in axes},
        "solver": asdict(scene.settings),
        "failure": {"tension_loss": scene.tension_loss, "both_modes": scene.both_modes},
        "outputs": outputs,
    }
    if scene.material is not None:
        data["material"] = {k: v for k, v in material_spec(scene.material).items() if v is not None}
    if scene.device is not None:
        data["device"] = scene.device.spec()
    text = to_toml(data)
    if parse_scene(_toml(text), text=text).fingerprint() != scene.fingerprint():  # pragma: no cover - a bug guard
        raise RuntimeError(f"scene {scene.name}: its TOML text does not reproduce it")
    return text


def _toml(text: str) -> dict:
    import tomllib

    return tomllib.loads(text)


_SCENES: dict[str, object] = {}


def job(scene) -> dict:
    """What every task of a sweep gets besides its chunk indices (plain data)."""
    from delens.sweep.provenance import code_fingerprint

    return {
        "scene": scene_text(scene),
        "fingerprint": scene.fingerprint(),
        "version": delens.__version__,
        "code": code_fingerprint(),
    }


def worker_scene(job: dict):
    """The scene of a task, parsed once per worker process, checked against the client's (scene,
    delens version and solver code)."""
    from delens.sweep.provenance import code_fingerprint

    if job["version"] != delens.__version__ or job["code"] != code_fingerprint():
        raise RuntimeError(
            f"this worker runs delens {delens.__version__} (solver code {code_fingerprint()[:12]}), the client "
            f"{job['version']} ({job['code'][:12]}): install the same delens on the client and every worker"
        )
    scene = _SCENES.get(job["fingerprint"])
    if scene is None:
        from delens.sweep.scene import parse_scene

        scene = parse_scene(_toml(job["scene"]), text=job["scene"])
        if scene.fingerprint() != job["fingerprint"]:
            raise RuntimeError(f"scene {scene.name}: parsed on the worker to a different scene (fingerprint mismatch)")
        _SCENES.clear()  # one scene at a time is what a sweep needs
        _SCENES[job["fingerprint"]] = scene
    return scene


def compute_task(job: dict, chunk: int, start: int, stop: int):
    """One Dask task: :func:`delens.sweep.compute_chunk` of designs ``start..stop-1``.

    Returns ``(chunk, (tables, status counts, seconds), worker address)``.
    """
    from delens.sweep.isolate import compute_isolated as compute_chunk

    scene = worker_scene(job)
    try:
        from distributed import get_worker

        address = get_worker().address
    except (ImportError, ValueError):
        address = "client"
    return chunk, compute_chunk(scene, chunk, start, stop), address


class WarmUp(_WorkerPlugin):
    """Worker plugin: parse the scene and compute one design when the worker joins, so the numba
    kernels are loaded (from the on-disk cache) once per worker process, never inside a task."""

    def __init__(self, job: dict):
        self.job = job

    def _warm(self) -> None:
        from delens.sweep.isolate import compute_isolated as compute_chunk

        compute_chunk(worker_scene(self.job), -1, 0, 1)

    async def setup(self, worker) -> None:
        # In a thread: the worker's event loop keeps answering heartbeats while numba loads.
        await asyncio.get_running_loop().run_in_executor(None, self._warm)


def worker_state() -> dict:
    """What a worker process holds (``client.run(worker_state)``): its pid, delens version, the
    scenes it has parsed and how many compiled signatures of the failure batches (which hold the
    failure kernel) it has loaded."""
    import os
    import sys

    state = {"pid": os.getpid(), "delens_version": delens.__version__, "scenes": list(_SCENES), "failure_kernel_signatures": 0}
    batch = sys.modules.get("delens._core.batch")  # the compiled batches that hold the failure kernel
    if batch is not None:
        state["failure_kernel_signatures"] = len(batch.failure_batch.signatures) + len(batch.failure_batch_parallel.signatures)
    return state


def local_cluster_options(workers: int) -> dict:
    """:class:`distributed.LocalCluster` options of ``local:N``: N processes of one thread, every
    port (scheduler, workers, nannies, the scheduler's HTTP server) on 127.0.0.1, any free port,
    no dashboard."""
    return dict(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
        worker_dashboard_address=None,
        silence_logs=logging.ERROR,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
    )


@contextmanager
def _workers_ignore_ctrl_c():
    """Start ``local:N``'s worker processes with SIGINT ignored (an ignored signal stays ignored in
    a spawned child, and Python then installs no KeyboardInterrupt handler): a terminal's Ctrl-C
    reaches the whole process group, and only the driver should act on it. The driver's own
    handler is back as soon as the cluster has started."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    restored = False

    def restore() -> None:
        nonlocal restored
        if not restored:
            signal.signal(signal.SIGINT, previous)
            restored = True

    try:
        _RESTORE_CTRL_C.append(restore)
        yield
    finally:
        _RESTORE_CTRL_C.clear()
        restore()


def _abandon_on_second_ctrl_c() -> None:
    """While ``local:N`` closes after a Ctrl-C: a second one SIGKILLs this process's children
    (the cluster's workers) and exits 130 at once (the committed chunks are on disk; the lock
    files left are stale and taken over by the next run, with a warning)."""
    import os
    import signal
    import sys
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def abandon(signum, frame) -> None:
        me = os.getpid()
        for entry in os.listdir("/proc") if os.path.isdir("/proc") else ():
            if entry.isdigit():
                try:
                    with open(f"/proc/{entry}/stat") as handle:
                        parent = int(handle.read().rsplit(")", 1)[1].split()[1])
                    if parent == me:
                        os.kill(int(entry), signal.SIGKILL)
                except (OSError, ValueError, IndexError):
                    continue
        print(
            "delens sweep: interrupted again: stopped at once; the committed chunks are kept: rerun with --resume",
            file=sys.stderr,
            flush=True,
        )
        os._exit(130)

    signal.signal(signal.SIGINT, abandon)


def _stop_local_workers(cluster) -> None:
    """SIGTERM ``local:N``'s worker processes: the driver writes every finished chunk itself, so
    a worker holds nothing to keep, and a graceful close of a busy cluster took ~3 s (0.3 s from
    Ctrl-C to exit with the workers stopped first, at load 7; docs/cluster.md)."""
    import os
    import signal

    for nanny in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(nanny, "pid", None)
        if pid:
            try:
                os.kill(pid, signal.SIGTERM)
            except OSError:  # already gone
                pass


#: Restores the driver's SIGINT handler once ``local:N``'s workers are up (see :func:`connect`).
_RESTORE_CTRL_C: list = []


@contextmanager
def connect(address):
    """A :class:`distributed.Client` for ``address`` (see :func:`parse_scheduler`), closed afterwards."""
    kind, value = parse_scheduler(address)
    distributed = require_distributed()
    if kind == "local":
        with (
            _workers_ignore_ctrl_c(),  # Ctrl-C is the driver's: it stops them (no worker tracebacks)
            distributed.LocalCluster(**local_cluster_options(value)) as cluster,
            distributed.Client(cluster, set_as_default=False) as client,
        ):
            for restore in list(_RESTORE_CTRL_C):  # the workers are up: Ctrl-C is the driver's again
                restore()
            try:
                yield client
            except KeyboardInterrupt:  # Ctrl-C (or SIGTERM): stop the workers, then close the cluster
                _abandon_on_second_ctrl_c()
                _stop_local_workers(cluster)
                raise
        return
    options = {"scheduler_file": str(value)} if kind == "file" else {"address": value}
    timeout = connect_timeout()
    try:
        client = distributed.Client(**options, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as error:
        raise ValueError(f"scheduler: could not connect to {value} within {timeout:g} s: {error}") from None
    try:
        yield client
    except SchedulerLost:  # nothing to tell the scheduler: close without waiting for it
        client.close(timeout=1)
        raise
    client.close()


def in_flight_limit(threads: int) -> int:
    """Chunk tasks kept in flight on a cluster of ``threads`` worker threads:
    :data:`IN_FLIGHT_PER_THREAD` per thread (at least that many while no worker has joined)."""
    return IN_FLIGHT_PER_THREAD * max(1, int(threads))


class _Window:
    """The in-flight limit of a run, from the cluster's worker threads, refreshed at most every
    :data:`WINDOW_REFRESH` s (workers join and leave: an adaptive or batch-queue cluster)."""

    def __init__(self, client):
        self.client = client
        self.checked = -math.inf
        self.value = in_flight_limit(0)

    def limit(self) -> int:
        now = time.monotonic()
        if now - self.checked >= WINDOW_REFRESH:
            self.checked = now
            self.value = in_flight_limit(sum(self.client.nthreads().values()))
        return self.value


#: Loggers whose messages on a lost connection (tracebacks of callbacks, reconnect attempts) the
#: one-line :class:`SchedulerLost` replaces while chunks run.
_CONNECTION_LOGGERS = ("tornado.application", "distributed.client", "distributed.comm", "distributed.core", "distributed.batched")


def _quiet_connection_logs():
    """Raise the connection loggers to CRITICAL; returns the function that restores them."""
    loggers = [logging.getLogger(name) for name in _CONNECTION_LOGGERS]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)

    def restore() -> None:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)

    return restore


def run_chunks(scene, pending, write, update, scheduler, *, retries: int = RETRIES) -> int:
    """Compute the chunks ``(chunk, start, stop)`` of the iterable ``pending`` on the cluster at
    ``scheduler``, calling ``write(chunk, result)`` and ``update(designs)`` on this process as
    results arrive (each chunk once). Submission is lazy: at most :func:`in_flight_limit` tasks
    exist at a time, the next one is submitted as one is written, and ``pending`` is read only as
    far as that (a grid of any size starts at once, in bounded memory). Returns the number of
    distinct worker processes that computed chunks."""
    pending = iter(pending)
    first = next(pending, None)
    if first is None:
        return 0
    pending = itertools.chain([first], pending)
    quiet: list = []
    try:
        return _run_on(scene, scheduler, pending, write, update, retries, quiet)
    finally:
        for restore in quiet:  # after the client is closed (closing a lost one logs too)
            restore()


def _run_on(scene, scheduler, pending, write, update, retries, quiet: list) -> int:
    """:func:`run_chunks` on a connected client; ``quiet`` gets the restorer of the connection loggers."""
    distributed = require_distributed()
    work = job(scene)
    token = uuid.uuid4().hex[:8]
    plugin = f"delens-warmup-{token}"
    workers: set[str] = set()
    lost = False
    with connect(scheduler) as client:
        inflight: dict = {}  # key: (future, chunk, start, stop)
        try:
            client.register_plugin(WarmUp(work), name=plugin)  # waits for the warm-up of every worker
            window = _Window(client)
            # with_results: the results are gathered in the client's event loop as tasks finish
            completed = distributed.as_completed(loop=client.loop, with_results=True, raise_errors=False)

            def top_up() -> None:
                specs = list(itertools.islice(pending, max(0, window.limit() - len(inflight))))
                if not specs:
                    return
                futures = client.map(
                    compute_task,
                    [work] * len(specs),
                    *zip(*specs),
                    key=[f"delens-chunk-{chunk:05d}-{token}" for chunk, _start, _stop in specs],
                    pure=False,
                    retries=retries,
                )
                for future, spec in zip(futures, specs):
                    inflight[future.key] = (future, *spec)
                completed.update(futures)

            top_up()
            quiet.append(_quiet_connection_logs())  # a lost scheduler is said in one line, not in logged tracebacks
            for future, result in completed:
                entry = inflight.get(future.key)
                if entry is None:  # pragma: no cover - a key completes once; never write a chunk twice
                    continue
                _future, chunk, start, stop = entry
                if future.status != "finished":  # error (after the retries) or cancelled
                    try:
                        # raises the task's exception; a task rerun after its worker was lost can
                        # finish between the yield and this check: then its result is the result
                        result = future.result()
                    except CancelledError:  # not by us: the client lost the scheduler
                        lost = True
                        raise SchedulerLost(
                            f"scheduler {scheduler}: the connection was lost while chunk {chunk} (designs {start}..{stop - 1}) "
                            "was running (the scheduler died or the network failed); the finished chunks are kept: "
                            "rerun with --resume"
                        ) from None
                    except BaseException as error:
                        error.add_note(
                            f"delens: the Dask task of chunk {chunk} (designs {start}..{stop - 1}) failed; "
                            "the finished chunks are on disk: rerun with --resume"
                        )
                        raise
                del inflight[future.key]
                future.release()
                _chunk, chunk_result, address = result
                write(chunk, chunk_result)
                workers.add(address)
                update(stop - start)
                top_up()
        except KeyboardInterrupt as interrupt:  # Ctrl-C: the driver says how many chunks were kept
            interrupt.abandoned = len(inflight)
            raise
        except OSError as error:  # distributed's CommClosedError and the like: the scheduler is gone
            from distributed.comm.core import CommClosedError

            if client.status == "running" and not isinstance(error, (CommClosedError, ConnectionError)):
                raise
            lost = True
            raise SchedulerLost(
                f"scheduler {scheduler}: the connection was lost ({type(error).__name__}); the finished chunks are "
                "kept: rerun with --resume"
            ) from None
        finally:
            if inflight and not lost:  # interrupted or failed: drop what is left (finished chunks are on disk)
                client.cancel([entry[0] for entry in inflight.values()])
            try:
                if not lost:
                    client.unregister_worker_plugin(plugin)
            except Exception:  # noqa: BLE001 - the cluster may be going away, or the plugin never got there
                pass
    return len(workers)


__all__ = [
    "INSTALL",
    "IN_FLIGHT_PER_THREAD",
    "MIN_CHUNK",
    "RETRIES",
    "DaskUnavailable",
    "WarmUp",
    "check_scheduler",
    "chunk_size",
    "compute_task",
    "connect",
    "in_flight_limit",
    "job",
    "local_cluster_options",
    "parse_scheduler",
    "require_distributed",
    "run_chunks",
    "scene_text",
    "worker_state",
]
