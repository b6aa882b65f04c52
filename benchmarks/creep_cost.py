"""The cost of creep solves (issue 22): one creep curve, a hold-limited voltage, a grid of designs.

Printed, with the machine's load average before and after (the machine is shared):
- one creep curve of the base case (b/B 4, v/a^3 0.16, B/A 2.76; Wang et al.'s VHB 4910
  branches; a step to phi = 0.2 held 600 s on 100 geometric time steps from 1e-3 s): wall time
  (median of repeats, one thread), lens shots and Newton iterations, and the same against the
  elastic failure search of the same design on the same mesh (a ratio from the same run);
- one hold-limited voltage (600 s hold, 60 steps): curves, time;
- a grid of designs (one creep curve each) on 1 and 2 threads (the kernels release the GIL):
  designs per second, and what a 1e4-design creep sweep would take on 2 threads;
- the sweep's creep rows of a grid of designs (``[outputs] creep``: the hold limits of four
  hold times from three shared curves, and one ramp, :mod:`delens.sweep.creep`) on 1 and 2
  threads, against the bisection of each hold (hold_limited_voltage): what the 1e4-design creep
  sweep takes on 2 threads.

Run: ``.venv/bin/python benchmarks/creep_cost.py [--designs N]`` (compiles first if needed).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import delens
from delens.lens_creep import CREEP_SETTINGS, creep_history, hold_limited_voltage, hold_limits
from delens.sweep.creep import CreepSpec, design_rows
from delens.viscoelastic import WANG_2016_VHB4910, WANG_2016_VHB4910_EQUILIBRIUM_PA
from delens.voltage_program import VoltageProgram

BRANCHES = WANG_2016_VHB4910.array(WANG_2016_VHB4910_EQUILIBRIUM_PA)


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def median_time(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=64, help="designs in the grid timing (default 64)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"load average before: {load()} ({os.cpu_count()} cpus)")
    design = delens.Design(prestretch=4.0, volume=0.16, size=2.76)
    times, voltages = VoltageProgram.step(0.2, 600.0).grid(steps=100, first_step=1e-3)
    rest = delens.rest_state(design, settings=CREEP_SETTINGS)
    x_rest = np.array([rest.apex_stretch, rest.pressure, rest.frame_stretch])
    creep_history(design, times, voltages, BRANCHES, rest_unknowns=x_rest)  # compile
    delens.failure_limit(design, settings=CREEP_SETTINGS)
    curve_time, (out, _) = median_time(
        lambda: creep_history(design, times, voltages, BRANCHES, rest_unknowns=x_rest), args.repeats
    )
    elastic_time, elastic = median_time(lambda: delens.failure_limit(design, settings=CREEP_SETTINGS), args.repeats)
    shots = int(out["lens_shots"].sum())
    iterations = int(out["newton_iterations"].sum())
    print(
        f"one creep curve ({len(times)} time nodes to 600 s, mesh {CREEP_SETTINGS.steps}/{CREEP_SETTINGS.actuator_steps}): "
        f"{curve_time * 1e3:.1f} ms, {shots} lens shots, {iterations} Newton iterations "
        f"({shots / (len(times) - 1):.1f} shots per time step)"
    )
    print(
        f"elastic failure search of the same design: {elastic_time * 1e3:.2f} ms "
        f"({elastic.lens_shots if hasattr(elastic, 'lens_shots') else 'n/a'} lens shots); creep curve / failure search = {curve_time / elastic_time:.1f}"
    )
    hold_time, hold = median_time(lambda: hold_limited_voltage(design, 600.0, BRANCHES, upper=0.5, steps=60), 1)
    print(f"hold-limited voltage (600 s, 60 steps): phi = {hold.voltage:.9f}, {hold.curves} curves, {hold_time * 1e3:.0f} ms")

    rng = np.random.default_rng(22)
    designs = [
        delens.Design(prestretch=float(p), volume=float(v), size=float(s))
        for p, v, s in zip(
            rng.uniform(2.0, 5.0, args.designs), rng.uniform(0.05, 0.5, args.designs), rng.uniform(1.5, 4.0, args.designs)
        )
    ]
    guesses = []
    for d in designs:
        r = delens.rest_state(d, settings=CREEP_SETTINGS)
        guesses.append(np.array([r.apex_stretch, r.pressure, r.frame_stretch]))
    step_times, step_voltages = VoltageProgram.step(0.15, 600.0).grid(steps=100, first_step=1e-3)

    def one(i):
        out, _ = creep_history(designs[i], step_times, step_voltages, BRANCHES, rest_unknowns=guesses[i])
        return int(np.sum(out["status"] == 0))

    rates = {}
    for workers in (1, 2):
        start = time.perf_counter()
        with ThreadPoolExecutor(workers) as pool:
            solved = sum(pool.map(one, range(len(designs))))
        elapsed = time.perf_counter() - start
        rates[workers] = len(designs) / elapsed
        print(
            f"grid of {len(designs)} designs (step to 0.15 held 600 s, 101 nodes each) on {workers} thread(s): {rates[workers]:.1f} designs/s ({solved} of {len(designs) * len(step_times)} nodes solved)"
        )
    print(
        f"a 1e4-design creep sweep (one curve each) on 2 threads: about {1e4 / rates[2]:.0f} s; speed-up 2/1 threads {rates[2] / rates[1]:.2f}"
    )
    holds = (1.0, 10.0, 60.0, 600.0)
    start = time.perf_counter()
    bisected = [hold_limited_voltage(design, h, BRANCHES, upper=0.5, steps=60, xtol=1e-6) for h in holds]
    bisect_time = time.perf_counter() - start
    start = time.perf_counter()
    shared = hold_limits(design, holds, BRANCHES)
    shared_time = time.perf_counter() - start
    print(
        f"hold limits of the base case for holds {holds} s: bisection per hold (60 steps, xtol 1e-6) "
        f"{sum(b.curves for b in bisected)} curves, {bisect_time * 1e3:.0f} ms; three shared curves "
        f"({shared.lens_shots} lens shots) {shared_time * 1e3:.0f} ms; largest difference "
        f"{max(abs(a / b.voltage - 1.0) for a, b in zip(shared.voltage, bisected)):.1e} relative"
    )
    spec = CreepSpec(hold_times=holds, ramp_rates=(0.01,))
    branches = spec.branch_array()
    relaxed = [delens.failure_limit(d, settings=CREEP_SETTINGS).voltage for d in designs]

    def creep_rows(i):
        rows = design_rows(spec, designs[i], relaxed[i], spec.settings(CREEP_SETTINGS), "anywhere", branches)
        return sum(row["status"] == "converged" for row in rows)

    sweep_rates = {}
    for workers in (1, 2):
        start, cpu = time.perf_counter(), time.process_time()
        with ThreadPoolExecutor(workers) as pool:
            converged = sum(pool.map(creep_rows, range(len(designs))))
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
        sweep_rates[workers] = len(designs) / elapsed
        print(
            f"creep rows (4 holds, 1 ramp) of {len(designs)} designs on {workers} thread(s): "
            f"{sweep_rates[workers]:.2f} designs/s, {cpu / len(designs) * 1e3:.0f} ms of CPU per design "
            f"({converged} of {len(designs) * spec.rows} rows converged)"
        )
        if workers == 1:
            cpu_per_design = cpu / len(designs)
    print(
        f"a 1e4-design creep sweep (4 holds, 1 ramp) on 2 threads: about {1e4 / sweep_rates[2]:.0f} s at this load; "
        f"{1e4 * cpu_per_design / 2:.0f} s on 2 idle cores (the CPU time of one thread, halved)"
    )
    print(f"load average after: {load()}")


if __name__ == "__main__":
    main()
