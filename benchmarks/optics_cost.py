"""What ``[outputs] optics`` adds to a table scene's designs, measured in one run.

``python benchmarks/optics_cost.py [--designs N] [--repeats R]``: the shipped tables scene (15
designs) and the first N designs of the grid scene, each computed by ``compute_chunk`` with and
without optics, interleaved R times in this process; the fastest round of each is kept (the
least disturbed on a shared machine). Prints the time ratio beside the load average, and the
work counted: lens shots of the failure search per design against the 2 lens shots (rest and
failure state) and the traced rays of the optics. Then the two parts alone (the failure batch,
and the optical columns from its records), which is the robust ratio on a loaded machine: the
end-to-end difference of two ~equal numbers is within the noise there.

Last, issue 23's question: the optical columns now against the optical columns of before
issue 23 (commit ``BEFORE``, exported with ``git archive`` and run in a subprocess on the same
designs), interleaved, fastest of each, for the default columns (exact Strehl ratio at the
least-RMS focus, continuous peak-to-valley, spot, colour) and for the full set (with the opt-in
``max_strehl = true`` and ``mtf_cpmm = 30``); the ratios and the load are printed in the same run.
``--against REV``: only that ratio for the full set at ``REV`` (e.g. ``main``) and now, and now's
default columns, ``max_strehl`` alone and ``mtf_cpmm`` alone (what each part adds).
"""

from __future__ import annotations

import argparse
import copy
import os
import re
import subprocess
import sys
import tarfile
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from delens.optics.performance import DEFAULT_FAN_RAYS, DEFAULT_PUPIL_RAYS
from delens.scenes import scene_path
from delens.sweep.chunk import compute_chunk
from delens.sweep.scene import parse_scene

OPTICS = {"lens_radius_mm": 3.8, "refractive_index": 1.40, "wavelength_nm": 587.6, "aperture": 0.9}
#: The full set: the default columns and the opt-in ones.
FULL = {**OPTICS, "max_strehl": True, "mtf_cpmm": 30.0}


def scenes(name: str, optics: dict = OPTICS):
    data = tomllib.loads(scene_path(name).read_text())
    data.setdefault("outputs", {})
    data["outputs"] = {"table": True}
    with_optics = copy.deepcopy(data)
    with_optics["outputs"]["optics"] = dict(optics)
    return parse_scene(data), parse_scene(with_optics)


def measure(name: str, designs: int | None, repeats: int) -> str:
    plain, optics = scenes(name)
    n = plain.size if designs is None else min(designs, plain.size)
    compute_chunk(optics, 0, 0, 1)  # load the cached kernels
    times = {"plain": [], "optics": []}
    tables = {}
    for _ in range(repeats):
        for label, scene in (("plain", plain), ("optics", optics)):
            began = time.perf_counter()
            tables[label], _counts, _seconds = compute_chunk(scene, 0, 0, n)
            times[label].append(time.perf_counter() - began)
    best = {k: min(v) for k, v in times.items()}
    table = tables["optics"]["table"].to_pandas()
    shots = table.lens_shots.to_numpy()
    converged = (table.rest_optics_status.astype(str) == "converged").sum() + (
        table.failure_optics_status.astype(str) == "converged"
    ).sum()
    rays = DEFAULT_PUPIL_RAYS + DEFAULT_FAN_RAYS
    return (
        f"{name}: {n} designs, best of {repeats}: table {best['plain'] / n * 1e3:.3f} ms/design, "
        f"with optics {best['optics'] / n * 1e3:.3f} ms/design, ratio {best['optics'] / best['plain']:.4f} "
        f"(+{(best['optics'] / best['plain'] - 1) * 100:.1f} %); work: failure-search lens shots per design "
        f"mean {np.mean(shots):.0f} (min {shots.min()}) vs 2 optics lens shots, {converged} converged optical states "
        f"x {rays} rays; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )


def components(name: str, designs: int | None, repeats: int, optics: dict = OPTICS) -> str:
    """The two parts alone, min of ``repeats`` interleaved rounds: the failure batch (what a
    table row costs) and the optical columns from its records (what optics adds; ``optics``
    the scene's optics table)."""
    from delens._core.batch import failure_batch, no_starts
    from delens._core.records import DESIGN_DTYPE, FAILURE_DTYPE, nan_records
    from delens.design import Design
    from delens.optics.columns import from_failure
    from delens.solver import design_parameters, tension_reading_code
    from delens.sweep.scene import AXES
    from delens.sweep.schema import _parameter_columns

    plain, optics = scenes(name, optics)
    n = plain.size if designs is None else min(designs, plain.size)
    params = _parameter_columns(plain, np.arange(n, dtype=np.int64))
    records = nan_records(n, DESIGN_DTYPE)
    valid = np.ones(n, dtype=np.bool_)
    for i in range(n):
        records[i] = design_parameters(Design(**{a: float(params[a][i]) for a in AXES}))
    settings = plain.settings.kernel_settings()
    failure = np.empty(n, FAILURE_DTYPE)
    times = {"failure": [], "optics": []}
    for _ in range(repeats):
        began = time.perf_counter()
        failure_batch(
            records,
            valid,
            np.arange(len(records)),
            no_starts(len(records)),
            tension_reading_code(plain.tension_loss),
            plain.both_modes,
            settings,
            failure,
        )
        times["failure"].append(time.perf_counter() - began)
        began = time.perf_counter()
        from_failure(optics.optics, records, valid, failure, plain.settings.steps, plain.settings.grading)
        times["optics"].append(time.perf_counter() - began)
    best = {k: min(v) for k, v in times.items()}
    return (
        f"{name}: {n} designs, parts alone, best of {repeats}: failure batch {best['failure'] / n * 1e3:.3f} ms/design, "
        f"optical columns {best['optics'] / n * 1e3:.4f} ms/design: optics adds {best['optics'] / best['failure'] * 100:.2f} % "
        f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)"
    )


#: The last commit before issue 23 (its optical columns: power, focal length, RMS).
BEFORE = "be32bf1"
_ROOT = Path(__file__).resolve().parent.parent


def _optics_ms(text: str) -> float:
    return float(re.search(r"optical columns ([0-9.]+) ms/design", text).group(1))


def against_before(name: str, designs: int | None, repeats: int, rounds: int = 2) -> str:
    """The optical columns' cost now (default columns, and the full set) over their cost at
    ``BEFORE``, all by :func:`components` (the old one from the old tree, in a subprocess),
    ``rounds`` interleaved runs each."""
    with tempfile.TemporaryDirectory() as scratch:
        archive = Path(scratch) / "before.tar"
        subprocess.run(["git", "-C", str(_ROOT), "archive", "-o", str(archive), BEFORE, "src", "benchmarks"], check=True)
        with tarfile.open(archive) as tar:
            tar.extractall(scratch, filter="data")
        code = (
            f"import sys; sys.path.insert(0, {str(Path(scratch) / 'benchmarks')!r}); import optics_cost; "
            f"print(optics_cost.components({name!r}, {designs!r}, {repeats!r}))"
        )
        environment = dict(os.environ, PYTHONPATH=str(Path(scratch) / "src"))
        subprocess.run([sys.executable, "-c", code], env=environment, check=True, capture_output=True)  # compile
        before, now, full = [], [], []
        for _ in range(rounds):
            run = subprocess.run([sys.executable, "-c", code], env=environment, check=True, capture_output=True, text=True)
            before.append(_optics_ms(run.stdout))
            now.append(_optics_ms(components(name, designs, repeats)))
            full.append(_optics_ms(components(name, designs, max(1, repeats // 3), FULL)))
    return (
        f"{name}: optical columns before issue 23 ({BEFORE}) {min(before):.4f} ms/design; now, default columns "
        f"{min(now):.4f} ms/design: ratio {min(now) / min(before):.2f}; full set (max_strehl = true, mtf_cpmm = 30) "
        f"{min(full):.4f} ms/design: ratio {min(full) / min(before):.2f} (fastest of {rounds} interleaved runs; "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)"
    )


def against_revision(revision: str, name: str, designs: int | None, repeats: int, rounds: int = 2) -> str:
    """Issue 23's ratio (the full set over the optical columns of ``BEFORE``) at ``revision``
    (e.g. ``main``) and now, in one run: ``BEFORE``'s default columns, ``revision``'s full set
    and this tree's full set, each by :func:`components` (the other trees from a ``git archive``
    in a subprocess), interleaved, fastest of ``rounds``."""
    with tempfile.TemporaryDirectory() as scratch:
        codes = {}
        for label, tree, optics in (("before", BEFORE, None), ("revision", revision, "FULL")):
            root = Path(scratch) / label
            root.mkdir()
            archive = root / "tree.tar"
            listed = subprocess.run(
                ["git", "-C", str(_ROOT), "ls-tree", "--name-only", tree], check=True, capture_output=True, text=True
            ).stdout.split()
            paths = [p for p in ("src", "benchmarks", "sweeps") if p in listed]  # sweeps: the scenes, where shipped
            subprocess.run(["git", "-C", str(_ROOT), "archive", "-o", str(archive), tree, *paths], check=True)
            with tarfile.open(archive) as tar:
                tar.extractall(root, filter="data")
            extra = "" if optics is None else ", optics_cost.FULL"
            code = (
                f"import sys; sys.path.insert(0, {str(root / 'benchmarks')!r}); import optics_cost; "
                f"print(optics_cost.components({name!r}, {designs!r}, {repeats!r}{extra}))"
            )
            codes[label] = (code, dict(os.environ, PYTHONPATH=str(root / "src")))
        for code, environment in codes.values():  # compile (or load the cache)
            subprocess.run([sys.executable, "-c", code], env=environment, check=True, capture_output=True)
        found = {"before": [], "revision": [], "now": [], "default": [], "max_strehl": [], "mtf": []}
        for _ in range(rounds):
            for label, (code, environment) in codes.items():
                run = subprocess.run([sys.executable, "-c", code], env=environment, check=True, capture_output=True, text=True)
                found[label].append(_optics_ms(run.stdout))
            found["now"].append(_optics_ms(components(name, designs, repeats, FULL)))
            for label, optics in (
                ("default", OPTICS),
                ("max_strehl", {**OPTICS, "max_strehl": True}),
                ("mtf", {**OPTICS, "mtf_cpmm": 30.0}),
            ):
                found[label].append(_optics_ms(components(name, designs, repeats, optics)))
    best = {k: min(v) for k, v in found.items()}
    return (
        f"{name}: optical columns before issue 23 ({BEFORE}) {best['before']:.4f} ms/design; full set "
        f"(max_strehl = true, mtf_cpmm = 30) at {revision} {best['revision']:.4f} ms/design: ratio "
        f"{best['revision'] / best['before']:.2f}; now {best['now']:.4f} ms/design: ratio {best['now'] / best['before']:.2f} "
        f"({best['revision'] / best['now']:.2f}x faster than {revision}); now by part: default columns "
        f"{best['default']:.4f} ms/design (ratio {best['default'] / best['before']:.2f}), max_strehl adds "
        f"{best['max_strehl'] - best['default']:.4f}, mtf_cpmm = 30 adds {best['mtf'] - best['default']:.4f} ms/design "
        f"(fastest of {rounds} interleaved runs; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--before-only", action="store_true", help="only the comparison with the optics before issue 23")
    parser.add_argument("--against", metavar="REV", help="only the full set now against the full set at REV (e.g. main)")
    args = parser.parse_args()
    if args.against:
        print(against_revision(args.against, "tables", None, 3 * args.repeats))
        print(against_revision(args.against, "grid", args.designs, args.repeats))
        return 0
    if args.before_only:
        print(against_before("tables", None, 3 * args.repeats))
        print(against_before("grid", args.designs, args.repeats))
        return 0
    print(measure("tables", None, args.repeats))
    print(measure("grid", args.designs, args.repeats))
    print(components("tables", None, 3 * args.repeats))
    print(components("grid", args.designs, args.repeats))
    print(against_before("tables", None, 3 * args.repeats))
    print(against_before("grid", args.designs, args.repeats))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
