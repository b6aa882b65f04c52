"""``delens sweep SCENE.toml [--out PATH] [--workers N] [--resume] [--scheduler ADDRESS]``: run a scene into Parquet.

A progress bar (points done, rate, ETA) on stderr while it runs; one summary line at the end
(points, failures by status, wall time). Exit status 0 when the sweep completed (designs that
failed are rows with their status, not an error of the run), 2 on bad input.
"""

from __future__ import annotations

from delens.sweep import MECHANISMS, execute_scene


def add_arguments(parser) -> None:
    parser.add_argument("scene", help="scene file, or the name of a shipped scene (grid, tables, fig2, ...)")
    parser.add_argument("--out", help="table path (default results/<name>.parquet); other outputs go beside it")
    parser.add_argument("--workers", type=int, default=1, help="parallel workers (default 1); this machine: use 2")
    parser.add_argument("--resume", action="store_true", help="keep the finished chunks of a killed run of the same scene")
    parser.add_argument(
        "--mechanism",
        choices=MECHANISMS,
        default="thread",
        help="with --workers > 1: threads over the GIL-free kernels (default), a process pool, or numba prange",
    )
    parser.add_argument("--chunk-size", type=int, default=None, help="designs per chunk (default: from the grid size)")
    parser.add_argument(
        "--layout",
        choices=["auto", "file", "dataset"],
        default="auto",
        help="one file per output, or a partitioned dataset directory (auto: dataset for large grids)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run the chunks on Dask: tcp://HOST:PORT of a running scheduler, a scheduler file "
        'PATH.json, or local:N (N local worker processes); needs pip install "delens[dask]"',
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    report = execute_scene(
        args.scene,
        out=args.out,
        workers=args.workers,
        resume=args.resume,
        progress=not args.no_progress,
        mechanism=args.mechanism,
        chunk_size=args.chunk_size,
        layout=args.layout,
        scheduler=args.scheduler,
    )
    print(report.summary())
    for key, path in report.paths.items():
        print(f"  {key}: {path}")
    return 0
