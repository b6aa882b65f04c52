"""``delens tables``: Tables I/II of the paper, computed by the shipped scene ``tables``,
beside the published values (``delens/data/published_tables.csv``)."""

from __future__ import annotations

import time

from delens.solver import Settings
from delens.studies.tables import format_tables, tables_frame


def add_arguments(parser) -> None:
    parser.add_argument(
        "--tension-loss",
        choices=["anywhere", "outer_edge"],
        default="anywhere",
        help="where loss of tension counts: anywhere in the actuator (default) or at the frame only",
    )
    parser.add_argument("--steps", type=int, default=Settings().steps, help="RK45 steps on the lens")
    parser.add_argument("--actuator-steps", type=int, default=Settings().actuator_steps, help="RK45 steps on the actuator")
    parser.add_argument("--scene", default="tables", help="the tables scene (default: the shipped scene tables)")
    parser.add_argument("--csv", help="also write the joined table to this CSV file")


def run(args) -> int:
    start = time.perf_counter()
    settings = Settings(steps=args.steps, actuator_steps=args.actuator_steps)
    table = tables_frame(args.scene, tension_loss=args.tension_loss, settings=settings)
    print(format_tables(table))
    print(
        f"tension_loss={args.tension_loss}, steps={args.steps}/{args.actuator_steps}, wall time {time.perf_counter() - start:.2f} s"
    )
    if args.csv:
        table.to_csv(args.csv, index=False)
    return 0 if (table.status == "converged").all() else 1
