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


@pytest.fixture
def kill_after():
    """:func:`kill_after_chunks`, for the kill-and-resume tests."""
    return kill_after_chunks
