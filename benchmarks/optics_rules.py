"""The image columns' rules against their reference paths, on the lenses of the tables scene and a
sample of the grid scene (at rest and at the failure limit; n = 1.40, a = 3.8 mm, aperture 0.9).

``python benchmarks/optics_rules.py [--stride N]``: for every traced state, the exact Strehl
ratio (:func:`delens.optics.pupil.strehl_ratio` against the reference rule, 16-point panels of 2
waves), the largest Strehl ratio over the focus (the scan, golden-section steps to 0.1 waves and
Brent's search against the scan and golden-section search, every pupil integral by the reference rule) and the MTF at 10, 30
and 50 cycles/mm (:func:`delens.optics.image.otf` against :func:`otf_reference`): the largest
differences, by the state's RMS wavefront error, beside the Strehl ratio's stated error
estimate; and the CPU time of each (``time.thread_time``, the same states, interleaved), with the
load average.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

import delens
from delens._core.codes import FocusScan
from delens.optics import kernel as k
from delens.optics.image import derivative_maxima, otf, otf_reference
from delens.optics.performance import DEFAULT_FAN_RAYS, DEFAULT_PUPIL_RAYS, _solved, _trace, light_vector, state_surface
from delens.optics.pupil import strehl_ratio, strehl_ratio_reference

LENS_RADIUS_MM = 3.8
INDEX = 1.40
WAVELENGTH_NM = 587.6
APERTURE = 0.9
FREQUENCIES_CPMM = (10.0, 30.0, 50.0)


def designs(stride: int):
    """The tables scene's 15 designs and every ``stride``-th design of the grid scene."""
    out = [delens.Design(p, v, 2.76) for p in (2, 3, 4, 5, 6) for v in (0.07, 0.16, 0.22)]
    grid = [(p, v, s) for p in np.linspace(1.5, 6.0, 40) for v in np.geomspace(0.02, 0.5, 40) for s in np.linspace(1.5, 6.0, 10)]
    out += [delens.Design(float(p), float(v), float(s)) for p, v, s in grid[::stride]]
    return out


def states(stride: int):
    """``(label, arrays, radius)`` of every solved state: the surface and the clear aperture."""
    found = []
    for i, design in enumerate(designs(stride)):
        for label, state in (("rest", delens.rest_state(design)), ("failure", delens.failure_limit(design))):
            if not _solved(state):
                continue
            code, r, sag, slope, curvature = state_surface(state, LENS_RADIUS_MM)
            if code != 0:
                continue
            found.append((f"{i}:{label}", (r, sag, slope, curvature), APERTURE * r[-1]))
    return found


def timed(function, *args):
    began = time.thread_time()
    value = function(*args)
    return value, time.thread_time() - began


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stride", type=int, default=97)
    args = parser.parse_args()
    light = light_vector(INDEX, 1.0, WAVELENGTH_NM, (math.nan, math.nan))
    frequencies = np.array(FREQUENCIES_CPMM)
    found = states(args.stride)
    for mode in (FocusScan.NONE, FocusScan.SEARCH, FocusScan.REFERENCE):  # compile (or load) before timing
        warm = _trace(found[0][1], light, found[0][2], DEFAULT_PUPIL_RAYS, DEFAULT_FAN_RAYS, np.array([]), False, mode)
    c = warm[2]["coefficients"]
    strehl_ratio(c), strehl_ratio_reference(c), otf(c, 0.1, 1.0), otf_reference(c, 0.1, 1.0)
    rows = []
    seconds = {"strehl": [0.0, 0.0], "max_strehl": [0.0, 0.0], "mtf": [0.0, 0.0]}
    for label, arrays, radius in found:
        traced = {}
        for mode in (FocusScan.SEARCH, FocusScan.REFERENCE):  # the kernel with each search (the rest is the same)
            traced[mode] = _trace(arrays, light, radius, DEFAULT_PUPIL_RAYS, DEFAULT_FAN_RAYS, np.array([]), False, mode)
        out, _fan, extra = traced[FocusScan.SEARCH]
        reference_out = traced[FocusScan.REFERENCE][0]
        if int(out[k.O_STATUS]) != 0:
            continue
        c = extra["coefficients"]
        s, t_rule = timed(strehl_ratio, c)
        s_ref, t_ref = timed(strehl_ratio_reference, c)
        seconds["strehl"][0] += t_rule
        seconds["strehl"][1] += t_ref
        hessian = derivative_maxima(c)[1]
        mtf = []
        for f in frequencies:
            nu = f * WAVELENGTH_NM * 1e-6 / (2.0 * out[k.O_NUMERICAL_APERTURE])
            m, t_rule = timed(otf, c, nu, hessian)
            m_ref, t_ref = timed(otf_reference, c, nu, hessian)
            seconds["mtf"][0] += t_rule
            seconds["mtf"][1] += t_ref
            mtf.append((m, m_ref))
        rows.append(
            dict(
                label=label,
                rms=out[k.O_RMS_WAVES],
                pv=out[k.O_PEAK_TO_VALLEY_WAVES],
                strehl=s,
                strehl_diff=abs(s - s_ref),
                strehl_error=out[k.O_STREHL_ERROR],
                max_strehl=out[k.O_MAX_STREHL],
                max_strehl_diff=out[k.O_MAX_STREHL] - reference_out[k.O_MAX_STREHL],
                max_strehl_relative=(out[k.O_MAX_STREHL] - reference_out[k.O_MAX_STREHL]) / reference_out[k.O_MAX_STREHL],
                focus_diff=out[k.O_MAX_STREHL_FOCUS_SHIFT_MM] - reference_out[k.O_MAX_STREHL_FOCUS_SHIFT_MM],
                mtf_diff=max((abs(a - b) for a, b in mtf if math.isfinite(a) or math.isfinite(b)), default=0.0),
                mtf_nan_agree=all(math.isfinite(a) == math.isfinite(b) for a, b in mtf),
            )
        )
    # The searches alone, timed on the kernel (the same states again, each mode in turn).
    for _label, arrays, radius in found:
        for slot, mode in ((0, FocusScan.SEARCH), (1, FocusScan.REFERENCE)):
            _value, with_scan = timed(
                _trace, arrays, light, radius, DEFAULT_PUPIL_RAYS, DEFAULT_FAN_RAYS, np.array([]), False, mode
            )
            _value, without = timed(
                _trace, arrays, light, radius, DEFAULT_PUPIL_RAYS, DEFAULT_FAN_RAYS, np.array([]), False, FocusScan.NONE
            )
            seconds["max_strehl"][slot] += max(with_scan - without, 0.0)
    rms = np.array([r["rms"] for r in rows])
    print(
        f"{len(rows)} traced states (tables scene, every {args.stride}th grid design; rest and failure), RMS {rms.min():.3g}-{rms.max():.3g} waves"
    )
    for low, high in ((0.0, 0.2), (0.2, 1.0), (1.0, 5.0), (5.0, 15.0), (15.0, math.inf)):
        chosen = [r for r in rows if low <= r["rms"] < high]
        if not chosen:
            continue
        ratio = max(r["strehl_diff"] / r["strehl_error"] for r in chosen if r["strehl_error"] > 0)
        print(
            f"RMS {low:g}-{high:g} waves, {len(chosen)} states: strehl |rule - reference| max "
            f"{max(r['strehl_diff'] for r in chosen):.2e} (at most {ratio:.1e} of its error estimate); max_strehl "
            f"rule - reference min {min(r['max_strehl_diff'] for r in chosen):.2e} max {max(r['max_strehl_diff'] for r in chosen):.2e} "
            f"(relative {min(r['max_strehl_relative'] for r in chosen):.2e} .. {max(r['max_strehl_relative'] for r in chosen):.2e}), "
            f"focus difference max {max(abs(r['focus_diff']) for r in chosen):.2e} mm; MTF (10/30/50 cpmm) |rule - reference| max "
            f"{max(r['mtf_diff'] for r in chosen):.2e}; NaN (over the work limit) alike: {all(r['mtf_nan_agree'] for r in chosen)}"
        )
    for name, (rule, reference) in seconds.items():
        print(
            f"{name}: rule {rule * 1e3:.1f} ms, reference {reference * 1e3:.1f} ms CPU over the states: "
            f"{reference / rule:.1f}x faster (load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
