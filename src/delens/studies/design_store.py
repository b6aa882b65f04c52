"""Design search, store: every evaluated design, keyed by its exact parameters (a search is a
sweep: ``resume`` reuses them), and the evaluations as a frame with their scores."""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from delens._core.codes import Status
from delens.studies.design_evaluate import PARAMETERS, RESULT_COLUMNS, score

# ---------------------------------------------------------------------------------------------
# The evaluation store (every evaluated design, keyed by its exact parameters).

_STORE_SCHEMA = pa.schema(
    [("evaluation", pa.int64()), ("phase", pa.string())]
    + [(p, pa.float64()) for p in PARAMETERS]
    + [(c, pa.float64()) for c in RESULT_COLUMNS]
)


#: The files an evaluation store writes in its partial directory.
_OWN_FILE = re.compile(r"_key\.json|batch-\d{5,}\.parquet|\.batch-\d{5,}\.parquet\.\d+\.tmp")


class EvaluationStore:
    """Every design evaluated for a problem: an in-memory dict keyed by the exact parameter row,
    flushed after each batch into ``<stem>.partial/batch-NNNNN.parquet`` (atomic) and merged at
    the end into ``<stem>.parquet``. ``resume=True`` loads both (if written for the same
    :meth:`DesignProblem.store_key`); otherwise an existing store is replaced."""

    def __init__(self, path: Path, key: dict, resume: bool):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.stem + ".partial")
        self.key = key
        self.rows: dict[tuple, tuple[int, str, np.ndarray]] = {}
        self.reused = 0  # lookups answered by a stored evaluation
        self.computed = 0  # designs evaluated by this run
        self.loaded = 0
        self._batch = 0
        self._pending: list[tuple] = []
        if resume:
            self._load()
        else:
            self._remove_partial(strict=True)
        self.partial.mkdir(parents=True, exist_ok=True)
        (self.partial / "_key.json").write_text(json.dumps(key, sort_keys=True))
        self._batch = 1 + max((int(p.stem[6:]) for p in self.partial.glob("batch-*.parquet")), default=-1)

    def _own_files(self) -> list[Path]:
        return [p for p in self.partial.iterdir() if _OWN_FILE.fullmatch(p.name)]

    def _remove_partial(self, strict: bool) -> None:
        """Remove the partial directory's own files (its key, batches and their temporaries) and
        the directory if nothing else is in it. ``strict``: refuse (``ValueError``) to touch a
        directory holding anything else, or batches without the key that marks them as a
        store's; otherwise leave the directory with the other files in place."""
        if not self.partial.exists() and not self.partial.is_symlink():
            return
        if self.partial.is_symlink() or not self.partial.is_dir():
            raise ValueError(f"{self.partial} exists and is not a directory an evaluation store made: refusing to remove it")
        own = self._own_files()
        others = sorted(p.name for p in self.partial.iterdir() if p not in own)
        unmarked = own and not (self.partial / "_key.json").is_file()
        if strict and (others or unmarked):
            what = f"files it did not write ({', '.join(others[:3])})" if others else "batches without the store's _key.json"
            raise ValueError(f"{self.partial} holds {what}: refusing to remove it; move it away or use another output path")
        for path in own:
            path.unlink()
        if not others:
            self.partial.rmdir()

    def _load(self) -> None:
        files = []
        if self.path.is_file():
            meta = json.loads(pq.read_schema(self.path).metadata[b"delens"])
            if meta.get("store_key") != json.loads(json.dumps(self.key)):
                raise ValueError(
                    f"resume: {self.path} was written for other settings or code ({meta.get('store_key')}); rerun without --resume"
                )
            files.append(self.path)
        key_file = self.partial / "_key.json"
        if key_file.is_file():
            if json.loads(key_file.read_text()) != json.loads(json.dumps(self.key)):
                raise ValueError(f"resume: {self.partial} was written for other settings or code; rerun without --resume")
            files += sorted(self.partial.glob("batch-*.parquet"))
        for path in files:
            table = pq.read_table(path).to_pandas()
            for row in table.itertuples(index=False):
                values = tuple(float(getattr(row, p)) for p in PARAMETERS)
                if values not in self.rows:
                    self.rows[values] = (
                        len(self.rows),
                        row.phase,
                        np.array([getattr(row, c, np.nan) for c in RESULT_COLUMNS], dtype=float),
                    )
        self.loaded = len(self.rows)

    def lookup(self, points: np.ndarray, phase: str, evaluate: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """Result rows for ``points`` (stored ones reused; the rest evaluated in one batch and stored)."""
        keys = [tuple(float(v) for v in row) for row in points]
        missing = []
        for k in keys:
            if k not in self.rows and k not in missing:
                missing.append(k)
        self.reused += sum(1 for k in keys if k in self.rows)
        if missing:
            results = evaluate(np.array(missing))
            for k, r in zip(missing, results):
                self.rows[k] = (len(self.rows), phase, r)
                self._pending.append(k)
            self.computed += len(missing)
            self.flush()
        return np.array([self.rows[k][2] for k in keys])

    def flush(self) -> None:
        if not self._pending:
            return
        table = self._table(self._pending)
        target = self.partial / f"batch-{self._batch:05d}.parquet"
        temporary = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        pq.write_table(table, temporary)
        os.replace(temporary, target)
        self._batch += 1
        self._pending = []

    def _table(self, keys) -> pa.Table:
        columns = {"evaluation": [self.rows[k][0] for k in keys], "phase": [self.rows[k][1] for k in keys]}
        for i, p in enumerate(PARAMETERS):
            columns[p] = [k[i] for k in keys]
        for j, c in enumerate(RESULT_COLUMNS):
            columns[c] = [float(self.rows[k][2][j]) for k in keys]
        return pa.table(columns, schema=_STORE_SCHEMA)

    def frame(self):
        """All evaluations as a DataFrame ordered by evaluation number."""
        keys = sorted(self.rows, key=lambda k: self.rows[k][0])
        return self._table(keys).to_pandas()

    def finish(self, metadata: dict) -> None:
        """Merge everything into ``self.path`` (with ``metadata``) and drop the partial directory."""
        self.flush()
        keys = sorted(self.rows, key=lambda k: self.rows[k][0])
        table = self._table(keys)
        meta = {**metadata, "store_key": self.key}
        table = table.replace_schema_metadata({b"delens": json.dumps(meta, default=str).encode()})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        temporary = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        pq.write_table(table, temporary)
        os.replace(temporary, self.path)
        self._remove_partial(strict=False)


def evaluations_frame(run):
    """Every evaluation with its objective, violation, penalised value and treatment (against the
    run's own budget; front rows were scored against their budget during the search)."""
    frame = run.store.frame()
    scores = [score(run.problem, row) for row in frame[list(RESULT_COLUMNS)].to_numpy()]
    frame["objective_value"] = [s[0] for s in scores]
    frame["violation"] = [s[1] for s in scores]
    frame["penalised"] = [s[2] for s in scores]
    frame["treatment"] = [s[3] for s in scores]
    frame["status"] = [Status.text_of(c) if math.isfinite(c) else "bad_input" for c in frame["status_code"]]
    return frame
