"""The Gent path through the material record against the code before the record, in one run
(issue 21: the model dispatch must not slow the Gent path by more than 5 %).

    python benchmarks/material_dispatch.py [--baseline 1d39318] [--new REV] [--designs 1000] [--pairs 5] [--repeats 3]

``--baseline`` is the last commit of main before the material record replaced ``inverse_jlim``
in the kernels (``git log --oneline -- src/delens/_core/material.py``: the record came with
6c0b0a9, merged into main after 1d39318). Its ``src/`` is extracted (``git archive``) into a
temporary directory (``--new``'s too, if given; else this checkout's ``src/`` is the new tree), and the same timing child runs in both source trees alternately (old,
new, old, new, ...): each child solves ``--designs`` designs drawn from the grid scene's axes
(seed 11) with the failure search (one thread, cold, default settings) ``--repeats`` times and
reports its best thread CPU time and wall time, its work counts and its records. Printed: each
pair's seconds per 1000 designs and new/old, the median ratio with the load average beside it,
whether the work counts and the records are identical (they must be: the record changes how
the material reaches the kernels, not the arithmetic).

The baseline tree compiles into its own cache directory (keyed to its source) on its first run
(about a minute of CPU time). Timings on a shared machine are noisy: quote the median ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
COUNTS = ("lens_shots", "actuator_shots", "newton_iterations")


def child(count: int, repeats: int, out_path: str) -> None:
    """Time the failure search on the grid sample in this process's source tree."""
    from delens._core.direct import failure_search
    from delens._core.records import FAILURE_DTYPE
    from delens.design import Design
    from delens.solver import DEFAULT_SETTINGS, design_parameters

    rng = np.random.default_rng(11)
    prestretch = np.linspace(1.5, 6.0, 40)
    volume = np.geomspace(0.02, 0.5, 40)
    size = np.linspace(1.5, 6.0, 10)
    designs = [
        design_parameters(
            Design(prestretch=prestretch[rng.integers(40)], volume=volume[rng.integers(40)], size=size[rng.integers(10)])
        )
        for _ in range(count)
    ]
    settings = DEFAULT_SETTINGS.kernel_settings()
    out = np.empty(count, FAILURE_DTYPE)
    failure_search(designs[0], 0, False, settings, out[0])  # loaded from the cache (or compiled)
    cpu = wall = np.inf
    for _ in range(repeats):
        began_cpu, began_wall = time.thread_time(), time.perf_counter()
        for i, design in enumerate(designs):
            failure_search(design, 0, False, settings, out[i])
        cpu = min(cpu, time.thread_time() - began_cpu)
        wall = min(wall, time.perf_counter() - began_wall)
    np.save(out_path, out)
    print(json.dumps({"cpu": cpu, "wall": wall, "load": os.getloadavg()[0]}))


def extract(revision: str, directory: Path) -> Path:
    """``src/`` of ``revision`` (``git archive``) under ``directory``."""
    directory.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", revision, "src"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(directory)], input=archive.stdout, check=True)
    return directory / "src"


def run_tree(source: Path, args, out_path: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(source))
    command = [sys.executable, __file__, "--child", str(out_path), "--designs", str(args.designs), "--repeats", str(args.repeats)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="1d39318", help="the revision before the material record")
    parser.add_argument("--new", help="a revision to time instead of this checkout's src/")
    parser.add_argument("--designs", type=int, default=1000)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.designs, args.repeats, args.child)
        return 0
    from delens.sweep.provenance import machine_line

    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        trees = {
            "old": extract(args.baseline, tmp / "old"),
            "new": ROOT / "src" if args.new is None else extract(args.new, tmp / "new"),
        }
        print(f"old: {args.baseline}; new: {args.new or ROOT / 'src'}")
        print(f"failure search, one thread, {args.designs} grid-sample designs, best of {args.repeats}; per 1000 designs:")
        ratios = {"cpu": [], "wall": []}
        for pair in range(args.pairs):
            figures = {name: run_tree(tree, args, tmp / f"{name}.npy") for name, tree in trees.items()}
            scale = 1000.0 / args.designs
            for key in ratios:
                ratios[key].append(figures["new"][key] / figures["old"][key])
            print(
                f"  pair {pair + 1}: CPU old {figures['old']['cpu'] * scale:.3f} s, new {figures['new']['cpu'] * scale:.3f} s, "
                f"new/old {ratios['cpu'][-1]:.3f} (wall {ratios['wall'][-1]:.3f}); load {figures['new']['load']:.2f}"
            )
        old, new = np.load(tmp / "old.npy"), np.load(tmp / "new.npy")
    print(
        f"median new/old: CPU time {np.median(ratios['cpu']):.3f}, wall {np.median(ratios['wall']):.3f} "
        f"(issue 21: at most 1.05); load average now {os.getloadavg()[0]:.2f}"
    )
    for name in COUNTS:
        print(f"  {name}: identical {np.array_equal(old[name], new[name])} (median {np.median(new[name]):.0f})")
    compared = [name for name in old.dtype.names if name in new.dtype.names and name not in COUNTS]
    worst = 0.0
    identical = True
    for name in compared:
        a, b = old[name], new[name]
        if a.dtype.kind == "f":
            identical &= np.array_equal(a, b, equal_nan=True)
            both = np.isfinite(a) & np.isfinite(b)
            worst = max(worst, float(np.max(np.abs(a[both] - b[both]) / np.maximum(np.abs(a[both]), 1e-300), initial=0.0)))
        else:
            identical &= np.array_equal(a, b)
    print(f"  records ({len(compared)} common fields): bit-identical {identical}; worst relative difference {worst:.2g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
