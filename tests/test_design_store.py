"""The design search's evaluation store never removes what it did not write (issue 24: nothing a
user owns is deleted): its ``<stem>.partial`` directory is replaced only when it holds the
store's own files."""

from __future__ import annotations

import numpy as np
import pytest

from delens.studies.design_evaluate import RESULT_COLUMNS
from delens.studies.design_store import EvaluationStore

KEY = {"problem": "test"}


def _evaluate(points):
    return np.ones((len(points), len(RESULT_COLUMNS)))


def _points():
    from delens.studies.design_evaluate import PARAMETERS

    return np.full((2, len(PARAMETERS)), 2.0) + np.arange(2)[:, None]


def test_a_partial_directory_with_a_users_file_is_refused_and_kept(tmp_path):
    partial = tmp_path / "search.partial"
    partial.mkdir()
    (partial / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="files it did not write \\(notes.txt\\)"):
        EvaluationStore(tmp_path / "search.parquet", KEY, resume=False)
    assert (partial / "notes.txt").read_text() == "mine"


def test_batches_without_the_stores_key_are_refused(tmp_path):
    partial = tmp_path / "search.partial"
    partial.mkdir()
    (partial / "batch-00000.parquet").write_bytes(b"not ours")
    with pytest.raises(ValueError, match="without the store's _key.json"):
        EvaluationStore(tmp_path / "search.parquet", KEY, resume=False)
    assert (partial / "batch-00000.parquet").read_bytes() == b"not ours"


def test_a_file_in_place_of_the_directory_is_refused(tmp_path):
    (tmp_path / "search.partial").write_text("mine")
    with pytest.raises(ValueError, match="not a directory"):
        EvaluationStore(tmp_path / "search.parquet", KEY, resume=False)
    assert (tmp_path / "search.partial").read_text() == "mine"


def test_its_own_partial_directory_is_replaced_and_removed_at_the_end(tmp_path):
    store = EvaluationStore(tmp_path / "search.parquet", KEY, resume=False)
    store.lookup(_points(), "initial", _evaluate)
    assert (tmp_path / "search.partial" / "batch-00000.parquet").is_file()
    again = EvaluationStore(tmp_path / "search.parquet", KEY, resume=False)  # a killed run's, replaced
    assert not (tmp_path / "search.partial" / "batch-00000.parquet").exists()
    again.lookup(_points(), "initial", _evaluate)
    again.finish({})
    assert (tmp_path / "search.parquet").is_file() and not (tmp_path / "search.partial").exists()


def test_finish_keeps_a_file_a_user_put_in_the_partial_directory(tmp_path):
    store = EvaluationStore(tmp_path / "search.parquet", KEY, resume=False)
    store.lookup(_points(), "initial", _evaluate)
    (tmp_path / "search.partial" / "notes.txt").write_text("mine")
    store.finish({})
    assert (tmp_path / "search.partial" / "notes.txt").read_text() == "mine"
    assert [p.name for p in (tmp_path / "search.partial").iterdir()] == ["notes.txt"]
