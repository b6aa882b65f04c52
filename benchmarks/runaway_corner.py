"""The neo-Hookean runaway corner (issue 25, item 4): what delens and the scipy baseline say there.

    python benchmarks/runaway_corner.py [--designs 24] [--seed 20261225] [--rtol 1e-10]
        [--baseline-seconds 60] [--no-baseline]

Designs drawn log-uniformly in the corner (b/B 5-100, v/a^3 3-100, B/A 10-1000, neo-Hookean,
the default breakdown field), the draw fixed by ``--seed``. For each: ``delens.failure_limit``
(default settings: status, mode, voltage, the continuation's end and its voltage over B/b) and
the scipy baseline (:func:`delens.reference.scipy_baseline.failure_limit` at ``--rtol``: status,
mode, voltage, where its continuation stopped over B/b; a baseline that runs longer than
``--baseline-seconds`` is stopped and shown as ``timeout``). Then the counts of each status and
which designs both converged (and whether within 1e-6, in the same mode) and which the baseline
solved where delens did not (its rest state not found, or on the ramp).
The load average is printed beside each time (shared cores: times drift with the load).
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import time
from collections import Counter

import numpy as np

import delens

CORNER = {"prestretch": (5.0, 100.0), "volume": (3.0, 100.0), "size": (10.0, 1000.0)}


def load() -> str:
    return open("/proc/loadavg").read().split()[0]


def draw(count: int, seed: int) -> list[delens.Design]:
    """``count`` neo-Hookean designs log-uniform in ``CORNER`` (one generator, axes in order)."""
    rng = np.random.default_rng(seed)
    axes = {name: np.exp(rng.uniform(math.log(lo), math.log(hi), count)) for name, (lo, hi) in CORNER.items()}
    return [
        delens.Design(float(axes["prestretch"][i]), float(axes["volume"][i]), float(axes["size"][i]), jlim=math.inf)
        for i in range(count)
    ]


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout


def baseline(design: delens.Design, rtol: float, seconds: int):
    """The scipy baseline's failure limit, or None after ``seconds``."""
    from delens.reference.scipy_baseline import failure_limit

    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        return failure_limit(design, rtol=rtol)
    except _Timeout:
        return None
    finally:
        signal.alarm(0)


def stopped_at(detail: str) -> float:
    """The voltage a baseline's continuation stopped at (from its ``detail``), or NaN."""
    found = re.search(r"stopped at phi = ([0-9.eE+-]+)", detail)
    return float(found.group(1)) if found else math.nan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=24)
    parser.add_argument("--seed", type=int, default=20261225)
    parser.add_argument("--rtol", type=float, default=1e-10, help="the baseline's tolerance (default 1e-10)")
    parser.add_argument("--baseline-seconds", type=int, default=60)
    parser.add_argument("--no-baseline", action="store_true")
    args = parser.parse_args()
    designs = draw(args.designs, args.seed)
    print(f"# {args.designs} designs, seed {args.seed}, baseline rtol {args.rtol:g}; f = phi / (B/b)")
    header = (
        f"{'#':>3} {'b/B':>7} {'v/a3':>7} {'B/A':>7} | {'delens':<14} {'mode':<4} {'f':>9} {'end':<14} {'f_end':>7}"
        f" {'s':>6} {'load':>5} | {'baseline':<14} {'mode':<4} {'f':>9} {'f_stop':>8} {'s':>6} {'load':>5}"
    )
    print(header)
    delens_counts: Counter = Counter()
    baseline_counts: Counter = Counter()
    agreements, disagreements, missed_at_rest, missed_on_ramp = [], [], [], []
    for i, design in enumerate(designs):
        limit_voltage = 1.0 / design.prestretch
        t0 = time.perf_counter()
        result = delens.failure_limit(design)
        seconds = time.perf_counter() - t0
        delens_load = load()
        delens_counts[result.status] += 1
        # the ramp's end (0 where the direct solve found the failure without a ramp: shown as NaN)
        end_voltage = result.continuation_end_voltage if result.continuation_end_voltage > 0.0 else math.nan
        line = (
            f"{i:>3} {design.prestretch:7.3f} {design.volume:7.3f} {design.size:7.2f} | {result.status:<14} {result.mode:<4}"
            f" {result.voltage / limit_voltage:9.6f} {result.continuation_end:<14}"
            f" {end_voltage / limit_voltage:7.4f} {seconds:6.1f} {delens_load:>5} |"
        )
        if args.no_baseline:
            print(line, flush=True)
            continue
        t0 = time.perf_counter()
        reference = baseline(design, args.rtol, args.baseline_seconds)
        seconds = time.perf_counter() - t0
        if reference is None:
            baseline_counts["timeout"] += 1
            line += f" {'timeout':<14} {'':<4} {'':>9} {'':>8} {seconds:6.1f} {load():>5}"
        else:
            baseline_counts[reference.status] += 1
            mode = reference.mode or "none"
            line += (
                f" {reference.status[:14]:<14} {mode:<4} {reference.voltage / limit_voltage:9.6f}"
                f" {stopped_at(reference.detail) / limit_voltage:8.5f} {seconds:6.1f} {load():>5}"
            )
            if result.status == "converged" and reference.status == "converged":
                agreed = reference.mode == result.mode and abs(result.voltage - reference.voltage) <= 1e-6 * reference.voltage
                (agreements if agreed else disagreements).append(i)
            if result.status != "converged" and reference.status == "converged":
                (missed_at_rest if result.continuation_end == "not_started" else missed_on_ramp).append(i)
        print(line, flush=True)
    print("delens:", dict(delens_counts))
    if not args.no_baseline:
        print("baseline:", dict(baseline_counts))
        print("both converged, same mode, within 1e-6:", agreements or "none")
        print("both converged, not within 1e-6 or another mode:", disagreements or "none")
        print("the baseline converged, delens did not: rest state not found", missed_at_rest or "none")
        print("the baseline converged, delens did not: on the ramp", missed_on_ramp or "none")


if __name__ == "__main__":
    main()
