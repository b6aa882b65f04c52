"""What an analytic Jacobian could save in the failure search: the forward-difference share of
its work, and the saving bounded with the variational shots' measured costs (issue 25, item 2).

    python benchmarks/jacobian_share.py [--designs 2000] [--seed 11] [--repeats 5]

The failure search (one thread, cold, default settings) on ``--designs`` designs drawn from the
grid scene's axes (the sample of benchmarks/failure_search.py), with the work counters of
:data:`delens._core.records.COUNTERS_DTYPE`: per design the lens and actuator shots, the
Jacobians and the forward-difference shots of their columns (two lens columns each; one
actuator column for a 3x3 Jacobian at fixed voltage, two scanned ones for a bordered 4x4).
Work is in lens-shot equivalents: an actuator shot counts at its cost relative to a lens shot,
measured here (thread CPU time, best of ``--repeats``), a scan of a recorded shot too.

The variational shots (removed: they lived in ``_core/variational.py``, with their benchmark
``benchmarks/analytic_jacobian.py``, until the commit that added this one; docs/speed.md) cost,
measured in that benchmark's last run (load 3.7-4.7, 20/32 steps): a lens shot with its
(l0, P) sensitivities 1.32 plain lens shots, an actuator shot with the l1(B) sensitivity 1.26
and with (l1(B), phi) 1.28 plain actuator shots. Two bounds follow:

- at each Jacobian, one variational lens shot at the point instead of the two difference
  columns (saves 0.68 lens shot), and for a bordered Jacobian one variational actuator shot
  (1.28, plus the scanned margins' sensitivities, counted free) instead of two scanned columns;
  the 3x3 Jacobian's single actuator column stays (a variational shot costs more);
- every lens shot variational (the Jacobian at an accepted point then comes free; the chord
  steps and rejected line-search trials waste it, counted free here): the lens work becomes
  1.32 (lens shots - difference columns).

Counts do not drift with the machine's load; the shot costs do (the load is printed beside them).
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from delens._core.continuation import make_scan, scan_recorded
from delens._core.direct import clear_warm_start, failure_search_from
from delens._core.newton import actuator_part, lens_part, make_workspace
from delens._core.records import FAILURE_DTYPE, WARM_START_DTYPE
from delens.design import Design
from delens.solver import DEFAULT_SETTINGS, design_parameters, failure_limit
from delens.sweep.provenance import machine_line

#: Costs of the variational shots over plain ones, measured with the removed prototype.
VARIATIONAL_LENS = 1.32
VARIATIONAL_ACTUATOR_1 = 1.26
VARIATIONAL_ACTUATOR_2 = 1.28


def grid_sample(count: int, seed: int) -> list[Design]:
    rng = np.random.default_rng(seed)
    prestretch = np.linspace(1.5, 6.0, 40)
    volume = np.geomspace(0.02, 0.5, 40)
    size = np.linspace(1.5, 6.0, 10)
    return [
        Design(prestretch=prestretch[rng.integers(40)], volume=volume[rng.integers(40)], size=size[rng.integers(10)])
        for _ in range(count)
    ]


@numba.njit(nogil=True)
def _lens_shots(n, x, design, settings, work):
    total = 0.0
    for i in range(n):
        total += lens_part(x[0] * (1.0 + 1e-12 * i), x[1], design, settings, work)[1]
    return total


@numba.njit(nogil=True)
def _actuator_shots(n, x, voltage, design, settings, work, recorded, scan):
    total = 0.0
    nodes = work.nodes if recorded else work.no_nodes
    for i in range(n):
        total += actuator_part(x[2] * (1.0 + 1e-12 * i), voltage, design, settings, work, nodes)[1]
        if recorded:
            scan_recorded(voltage, design, settings, work, scan)
    return total


def shot_costs(repeats: int) -> tuple[float, float, float]:
    """Thread CPU seconds of a lens shot, an actuator shot and a recorded + scanned actuator shot
    (the paper's base design at 0.9 of its failure voltage)."""
    base = Design(prestretch=4.0, volume=0.16, size=2.76)
    limit = failure_limit(base)
    design = design_parameters(base)
    settings = DEFAULT_SETTINGS.kernel_settings()
    work = make_workspace(settings.actuator_steps)
    x = np.array([limit.apex_stretch, limit.pressure, limit.frame_stretch])
    voltage = 0.9 * limit.voltage
    scan = make_scan()
    runs = (
        lambda n: _lens_shots(n, x, design, settings, work),
        lambda n: _actuator_shots(n, x, voltage, design, settings, work, False, scan),
        lambda n: _actuator_shots(n, x, voltage, design, settings, work, True, scan),
    )
    costs = []
    for run in runs:
        run(10)
        best = np.inf
        for _ in range(repeats):
            began = time.thread_time()
            run(2000)
            best = min(best, (time.thread_time() - began) / 2000)
        costs.append(best)
    return tuple(costs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine_line())
    settings = DEFAULT_SETTINGS.kernel_settings()
    work = make_workspace(settings.actuator_steps)
    out = np.empty(1, FAILURE_DTYPE)
    starts = np.empty(2, WARM_START_DTYPE)
    fields = ("lens_shots", "actuator_shots", "newton_iterations", "jacobians", "jacobian_lens_shots", "jacobian_actuator_shots")
    counts = np.zeros((args.designs, len(fields)))
    for i, design in enumerate(grid_sample(args.designs, args.seed)):
        clear_warm_start(starts[0])
        failure_search_from(design_parameters(design), 0, False, settings, work, out[0], starts[0], starts[1])
        counts[i] = [work.counters[0][name] for name in fields]
    lens_cost, actuator_cost, scanned_cost = shot_costs(args.repeats)
    load = os.getloadavg()[0]
    actuator = actuator_cost / lens_cost
    scan = (scanned_cost - actuator_cost) / lens_cost
    print(
        f"shot costs (load {load:.2f}): lens {lens_cost * 1e6:.2f} us, actuator {actuator_cost * 1e6:.2f} us "
        f"({actuator:.2f} lens shots), a scan of a recorded actuator shot {scan:.2f} lens shots"
    )
    print(f"\n== failure search, {args.designs} grid-sample designs (seed {args.seed}), per design: median / mean")
    for j, name in enumerate(fields):
        print(f"  {name:24s} {np.median(counts[:, j]):6.1f} / {counts[:, j].mean():6.2f}")
    lens, act, _, jac, jac_lens, jac_act = (counts[:, j] for j in range(len(fields)))
    bordered = jac_act - jac  # a bordered Jacobian has two actuator columns, a 3x3 one
    # A design's shot work in lens-shot equivalents (scans: the bordered solve scans every
    # actuator shot but those of the 3x3 solves; counted on the difference columns only).
    work_now = lens + act * actuator + 2.0 * bordered * scan
    at_jacobians = lens - (2.0 - VARIATIONAL_LENS) * jac + (act - (2.0 - VARIATIONAL_ACTUATOR_2) * bordered) * actuator
    every_lens = VARIATIONAL_LENS * (lens - jac_lens) + act * actuator + 2.0 * bordered * scan
    print(
        f"\n  forward-difference share: lens {jac_lens.sum() / lens.sum():.2f} of the lens shots, actuator "
        f"{jac_act.sum() / act.sum():.2f} of the actuator shots; {bordered.mean():.2f} bordered and "
        f"{(jac - bordered).mean():.2f} 3x3 Jacobians per design"
    )
    print(f"  shot work per design (lens-shot equivalents): median {np.median(work_now):.1f}, mean {work_now.mean():.1f}")
    for label, work_then in (
        ("a variational shot at each Jacobian", at_jacobians),
        ("every lens shot variational", every_lens),
    ):
        print(
            f"  {label:38s}: median {np.median(work_then):.1f}, mean {work_then.mean():.1f} "
            f"(at best {work_then.sum() / work_now.sum():.2f} of today's work)"
        )
    print(f"  3x3 actuator column as a variational shot instead: {VARIATIONAL_ACTUATOR_1 - 1.0:+.2f} actuator shot each")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
