"""Shared test helpers."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest


def kill_after_chunks(command, chunks_dir: Path, chunks: int) -> int:
    """Run ``command`` in its own session, SIGKILL its whole process group once ``chunks``
    chunks are committed (their manifest records ``_manifest/chunk-*.json`` are on disk);
    return how many are committed after the kill."""
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        while len(list(chunks_dir.glob("_manifest/chunk-*.json"))) < chunks:
            assert process.poll() is None, process.stderr.read().decode()
            time.sleep(0.001)
        os.killpg(process.pid, signal.SIGKILL)
    finally:
        process.wait()
    assert process.returncode == -signal.SIGKILL
    return len(list(chunks_dir.glob("_manifest/chunk-*.json")))


@pytest.fixture(scope="session")
def warm_kernels():
    """Load the core kernels once in this process (compile them if numba's on-disk cache is cold)
    before tests that start processes: those then load the cache instead of each compiling the
    kernels (about a minute of CPU per process on a fresh checkout, two at once for a cluster)."""
    from delens.sweep.isolate import compute_isolated
    from delens.sweep.scene import parse_scene

    grid = {"prestretch": [4.0], "volume": [0.16], "size": [2.76]}
    scene = parse_scene({"scene": {"name": "warm"}, "grid": grid, "outputs": {"table": True, "curves": {"points": 3}}})
    compute_isolated(scene, -1, 0, 1)  # the failure batch (tables) and the curve batch


@pytest.fixture
def kill_after(warm_kernels):
    """:func:`kill_after_chunks`, for the kill-and-resume tests."""
    return kill_after_chunks
