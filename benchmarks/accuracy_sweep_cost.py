"""What the accuracy target costs on the shipped scenes: the table scene and a 500-design
sub-grid of the grid scene (every 4th prestretch and volume, every 2nd size), each run at
``rtol = None`` (one fixed 20/32 solve) and at the default target, in the same process.

Prints wall times (with the load average: the machine is shared), the ratio, and the rows
refined. Run: ``.venv/bin/python benchmarks/accuracy_sweep_cost.py``.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from delens.sweep import read_output, run_scene

GRID = {
    "scene": {"name": "grid_sub"},
    "grid": {
        "prestretch": list(np.linspace(1.5, 6.0, 40)[::4]),
        "volume": list(np.geomspace(0.02, 0.5, 40)[::4]),
        "size": list(np.linspace(1.5, 6.0, 10)[::2]),
    },
    "outputs": {"table": True},
}
TABLES = {
    "scene": {"name": "tables_cost"},
    "grid": {"prestretch": [2.0, 3.0, 4.0, 5.0, 6.0], "volume": [0.07, 0.16, 0.22], "size": [2.76]},
    "outputs": {"table": True},
}


def run(scene: dict, rtol, out: Path) -> tuple[float, object]:
    scene = {**scene, "solver": {} if rtol == "default" else {"rtol": rtol}}
    if rtol is None:
        scene["solver"] = {"rtol": "none"}
    began = time.perf_counter()
    paths = run_scene(scene, out, progress=False)
    return time.perf_counter() - began, read_output(paths["table"])


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run(TABLES, "default", Path(tmp) / "warm.parquet")  # compile / load the caches
        for name, scene in (("tables", TABLES), ("grid sub-sample", GRID)):
            for repeat in range(1):
                tag = scene["scene"]["name"]
                fixed_time, fixed = run(scene, None, Path(tmp) / f"{tag}_f{repeat}.parquet")
                target_time, target = run(scene, "default", Path(tmp) / f"{tag}_t{repeat}.parquet")
                refined = int((target.steps > 20).sum())
                # Work in RHS-evaluation units (shots x steps): the fixed run's rows at 20/32, plus,
                # for a refined row, its extra shots (cumulative over the levels) at its final mesh
                # (exact for rows refined once; an upper bound for rows refined more often).
                fixed_work = fixed.lens_shots * 20 + fixed.actuator_shots * 32
                extra = (target.lens_shots - fixed.lens_shots) * target.steps + (
                    target.actuator_shots - fixed.actuator_shots
                ) * target.actuator_steps
                work_ratio = (fixed_work.sum() + extra[target.steps > 20].sum()) / fixed_work.sum()
                same = np.array_equal(fixed.voltage.to_numpy(), target.voltage.to_numpy(), equal_nan=True)
                print(
                    f"{name}: {len(target)} designs; fixed 20/32 {fixed_time:.2f} s, target 1e-6 {target_time:.2f} s "
                    f"(ratio {target_time / fixed_time:.3f}); work ratio {work_ratio:.4f}; refined {refined}; "
                    f"statuses { {k: int(v) for k, v in target.status.value_counts().items() if v} }; "
                    f"voltages identical to fixed: {same}; load {os.getloadavg()[0]:.2f}"
                )


if __name__ == "__main__":
    main()
