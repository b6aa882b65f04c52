"""``delens tables``: Tables I/II of the paper, computed, beside the published values."""

from __future__ import annotations

import time

from delens.solver import Settings
from delens.tables import compute_tables, format_tables


def add_arguments(parser) -> None:
    parser.add_argument("--tension-loss", choices=["anywhere", "outer_edge"], default="anywhere",
                        help="where loss of tension counts: anywhere in the actuator (default) or at the frame only")
    parser.add_argument("--steps", type=int, default=Settings().steps, help="RK45 steps per ODE segment")
    parser.add_argument("--csv", help="also write the joined table to this CSV file")


def run(args) -> int:
    start = time.perf_counter()
    settings = Settings(steps=args.steps, actuator_steps=args.steps)
    table = compute_tables(args.tension_loss, settings)
    print(format_tables(table))
    print(f"tension_loss={args.tension_loss}, steps={args.steps}, wall time {time.perf_counter() - start:.2f} s")
    if args.csv:
        table.to_csv(args.csv, index=False)
    return 0 if (table.status == "converged").all() else 1
