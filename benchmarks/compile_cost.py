"""Where the first run's time goes: numba compiles, per kernel, from an empty cache (issue 25).

    python benchmarks/compile_cost.py [--steps tables,grid,api,optics] [--cache DIR] [--source DIR]

Each step runs in a fresh process and is measured as that process's CPU time (user + sys, the
operating system's accounting: on this shared machine wall time measures the other sessions'
load, CPU time much less so), with the load average printed beside it. Inside the process a
numba compile-event listener (``numba.core.event``) times every dispatcher compile, exclusive
of the compiles it triggers (its callees), in process CPU time: the table lists the kernels by
that exclusive cost, with the number of signatures compiled (more than one: a kernel compiled
for several argument types, e.g. integer literals).

``--source DIR`` runs the steps on another checkout's ``src`` (first on the children's path: e.g.
``git archive COMMIT src | tar -x -C /tmp/before``), for a before/after in one session.

Steps, in order, sharing one cache that starts empty (``--cache``, default a new temporary
directory):

- ``tables``: ``delens tables``;
- ``grid``: the README's main job, ``delens sweep grid --workers 2`` (into a temporary directory),
  after ``tables`` (so: what it adds; run ``--steps grid`` alone for its cold cost);
- ``api``: the first ``rest_state``, ``characteristic_curve`` and ``failure_limit`` after a sweep;
- ``optics``: the first ``optical_performance`` after a sweep.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: What runs in the child: the listener, then the step's code.
CHILD = r"""
import json, os, sys, time
import delens  # first, as a command does: it chooses numba's LLVM level (NUMBA_OPT) and compiles nothing
import numba
from numba.core import event

stack, stats = [], {}


class Timer(event.Listener):
    def on_start(self, ev):
        stack.append([ev.data["dispatcher"], time.process_time(), 0.0])

    def on_end(self, ev):
        dispatcher, start, inner = stack.pop()
        spent = time.process_time() - start
        function = dispatcher.py_func
        row = stats.setdefault(f"{function.__module__}.{function.__qualname__}", [0, 0.0, 0.0])
        row[0] += 1
        row[1] += spent - inner
        row[2] += spent
        if stack:
            stack[-1][2] += spent


event.register("numba:compile", Timer())
start = time.process_time()
exec(compile(os.environ["COMPILE_COST_CODE"], "<step>", "exec"))
json.dump({"cpu": time.process_time() - start, "kernels": stats, "opt": int(numba.config.OPT)}, open(os.environ["COMPILE_COST_OUT"], "w"))
"""

STEPS = {
    "tables": "from delens.cli import main\nmain(['tables'])",
    "grid": "from delens.cli import main\nmain(['sweep', 'grid', '--workers', '2', '--no-progress', '--out', os.environ['COMPILE_COST_TMP'] + '/grid'])",
    "api": (
        "from delens import Design, rest_state, characteristic_curve, failure_limit\n"
        "d = Design(prestretch=3.0, volume=0.16, size=2.76)\n"
        "for f in (lambda: rest_state(d), lambda: characteristic_curve(d, [0.0, 0.05, 0.1]), lambda: failure_limit(d)):\n"
        "    t = time.process_time(); f(); print(f'    {time.process_time() - t:6.1f} s CPU', file=sys.stderr)\n"
    ),
    "optics": (
        "from delens import Design, failure_limit, optical_performance\n"
        "limit = failure_limit(Design(prestretch=3.0, volume=0.16, size=2.76))\n"
        "t = time.process_time()\n"
        "optical_performance(limit, lens_radius_mm=2.0, refractive_index=1.4)\n"
        "print(f'    optical_performance: {time.process_time() - t:.1f} s CPU', file=sys.stderr)\n"
    ),
}


def run_step(name: str, cache: Path, scratch: Path, top: int, source: str | None = None) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before = os.getloadavg()[0]
    wall = time.perf_counter()
    out = scratch / f"{name}.json"
    env = dict(os.environ, DELENS_CACHE_DIR=str(cache), COMPILE_COST_CODE=STEPS[name], COMPILE_COST_OUT=str(out))
    env["COMPILE_COST_TMP"] = str(scratch)
    if source:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [source, env.get("PYTHONPATH")]))
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    result = json.loads(out.read_text()) if out.exists() else {"cpu": float("nan"), "kernels": {}}
    kernels = result["kernels"]
    compile_cpu = sum(row[1] for row in kernels.values())
    ours = {k: v for k, v in kernels.items() if k.startswith("delens.")}
    print(
        f"{name}: process CPU {cpu:.1f} s (user+sys), of which numba compiles {compile_cpu:.1f} s; "
        f"{len(ours)} delens kernels, {sum(v[0] for v in ours.values())} signatures; LLVM level {result.get('opt', '?')}; wall {wall:.1f} s; "
        f"load {load_before:.2f} -> {os.getloadavg()[0]:.2f}; exit {done.returncode}"
    )
    for line in done.stderr.splitlines():
        if line.startswith("    ") or line.startswith("delens: compiling"):
            print(line)
    if done.returncode:
        print(done.stderr[-2000:])
    rows = sorted(kernels.items(), key=lambda item: -item[1][1])
    print(f"    {'exclusive s':>11} {'inclusive s':>11} {'sigs':>4}  kernel")
    for key, (count, exclusive, inclusive) in rows[:top]:
        print(f"    {exclusive:11.2f} {inclusive:11.2f} {count:4d}  {key}")
    return {"cpu": cpu, "compile": compile_cpu}


def main(argv: list[str] | None = None) -> int:
    sys.stdout.reconfigure(line_buffering=True)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", default="tables,grid,api,optics", help="comma-separated, from: " + ", ".join(STEPS))
    parser.add_argument("--cache", help="the cache directory (default: a new, empty temporary one)")
    parser.add_argument("--top", type=int, default=15, help="kernels listed per step")
    parser.add_argument(
        "--source", help="run the steps on this source directory (a checkout's src) instead of the installed delens"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="delens-compile-") as scratch:
        cache = Path(args.cache) if args.cache else Path(scratch) / "cache"
        print(
            f"cache {cache} (empty: {not cache.exists() or not any(cache.iterdir())}); {os.cpu_count()} cores; source {args.source or 'installed'}"
        )
        for name in args.steps.split(","):
            run_step(name.strip(), cache, Path(scratch), args.top, args.source)
    return 0


if __name__ == "__main__":
    sys.exit(main())
