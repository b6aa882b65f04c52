"""The cost of a design per material model, against Gent, in one run (issue 21).

    python benchmarks/material_cost.py [--repeats 3] [--models NAME ...]

A 1000-design grid (b/B 1.5-5 x v/a^3 0.02-1 x B/A 1.5-8, 10 values each, geometric in v/a^3
and B/A) solved to the default accuracy target on one thread by :func:`delens.explore` for
each material: Gent (J_lim = 120) without a material and through the paper's material record
(the two must give the same bits), Mooney-Rivlin (C2/(C1+C2) = 0.2), the VHB 4910
Arruda-Boyce record and Ogden's three-term fit to Treloar's rubber. Printed per model: the
statuses, the counted work per design (lens shots, actuator shots, Newton iterations: these do
not drift with the machine's load) and its ratio to Gent, and the single-thread time, the best
of ``--repeats`` interleaved rounds (CPU time of this process: the solve runs on one thread,
so a loaded machine slows the wall time, not this), with its ratio to Gent and the load average
beside it. Each model's line is printed as soon as its rounds are done.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import delens
from delens import materials
from delens.sweep.provenance import machine_line

GRID = dict(
    prestretch=np.linspace(1.5, 5.0, 10),
    volume=np.geomspace(0.02, 1.0, 10),
    size=np.geomspace(1.5, 8.0, 10),
)
MODELS = {
    "gent (jlim 120)": None,
    "gent (paper material)": materials.PAPER_VHB,
    "mooney_rivlin": materials.Material("mr", "mooney_rivlin", {"c1_pa": 0.4, "c2_pa": 0.1}, relative_permittivity=1.0),
    "arruda_boyce (vhb4910)": materials.VHB4910_ARRUDA_BOYCE,
    "ogden (Treloar, 3 terms)": materials.Material(
        "treloar",
        "ogden",
        {"mu_1_pa": 0.63e6, "alpha_1": 1.3, "mu_2_pa": 0.0012e6, "alpha_2": 5.0, "mu_3_pa": -0.01e6, "alpha_3": -2.0},
        relative_permittivity=1.0,
    ),
}
COUNTS = ("lens_shots", "actuator_shots", "newton_iterations")


def solve(material):
    # One breakdown field for every model (the paper's), so that the models differ only in the membrane.
    extra = {"breakdown_field": delens.design.DEFAULT_BREAKDOWN_FIELD} if material is not None else {}
    began = time.process_time()
    frame = delens.explore(**GRID, material=material, workers=1, progress=False, **extra)
    return frame, time.process_time() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument(
        "--models", nargs="+", choices=list(MODELS), default=list(MODELS), help="the models to time (Gent first, always)"
    )
    args = parser.parse_args()
    chosen = {name: MODELS[name] for name in MODELS if name in args.models or name == "gent (jlim 120)"}
    print(machine_line())
    for material in chosen.values():  # compile every model's kernels before timing
        delens.explore(2.0, 0.1, 2.0, material=material, workers=1, progress=False)
    header = f"{'model':26s} {'s/1000':>7s} {'x gent':>7s}  " + "  ".join(f"{c:>18s}" for c in COUNTS) + "  statuses"
    print(f"1000 designs per model, one thread, CPU time, best of {args.repeats}")
    print(header, flush=True)
    gent, gent_seconds = None, None
    for name, material in chosen.items():
        best = float("inf")
        for _ in range(args.repeats):
            frame, seconds = solve(material)
            best = min(best, seconds)
        if gent is None:
            gent, gent_seconds = frame, best
        counts = []
        for column in COUNTS:
            mean = frame[column].mean()
            counts.append(f"{mean:8.2f} ({mean / gent[column].mean():5.2f}x)")
        statuses = ", ".join(f"{k} {v}" for k, v in frame.status.astype(str).value_counts().items())
        print(
            f"{name:26s} {best:7.3f} {best / gent_seconds:7.2f}  " + "  ".join(f"{c:>18s}" for c in counts) + f"  {statuses}"
            f"  (load {os.getloadavg()[0]:.2f})",
            flush=True,
        )
        if name == "gent (paper material)":
            same = frame[["voltage", "rho_min_over_a", "status"]].equals(gent[["voltage", "rho_min_over_a", "status"]])
            print(f"  the paper's material record gives the same bits as jlim = 120: {same}", flush=True)


if __name__ == "__main__":
    main()
