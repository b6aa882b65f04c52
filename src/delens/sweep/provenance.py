"""Provenance of results: the solver-code fingerprint and the machine they were computed on."""

from __future__ import annotations

import functools
import hashlib
import os
import platform
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]
#: The source the results depend on: the whole core, the API (with the refinement and the
#: records-to-columns path), the optics (the table's optical columns) and the chunk computation.
RESULT_SOURCES = (
    "_core/*.py",
    "optics/*.py",
    "design.py",
    "solver.py",
    "refine.py",
    "failure_columns.py",
    "sweep/scene.py",
    "sweep/schema.py",
    "sweep/chunk.py",
    # the membrane's constants and the physical and creep columns of a table (issues 21, 22)
    "materials.py",
    "sweep/physical.py",
    "sweep/creep.py",
    "lens_creep.py",
    "viscoelastic.py",
    "voltage_program.py",
)


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over :data:`RESULT_SOURCES`: a resumed sweep must not mix chunks computed by
    different solver code (the version number does not change with every edit)."""
    digest = hashlib.sha256()
    for pattern in RESULT_SOURCES:
        for path in sorted(_PACKAGE.glob(pattern)):
            digest.update(path.relative_to(_PACKAGE).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown cpu"


def machine() -> dict:
    """The machine, for result metadata."""
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
    }


def machine_line() -> str:
    """Machine, versions and the load average, one line (timings on a shared machine are noisy)."""
    import numba
    import numpy as np
    import scipy

    load = os.getloadavg()
    return (
        f"machine: {cpu_model()}, {os.cpu_count()} cpus, {platform.system()} {platform.release()}; "
        f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
