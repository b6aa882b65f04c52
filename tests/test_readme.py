"""The README stays a first page that tells the truth: every figure it quotes beside a link to
a results file appears in that file, its commands are the ones .ci/run runs, it stays short."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
LINK = re.compile(r"\[[^\]]*\]\((results/[^)#\s]+)\)")
NUMBER = re.compile(r"(?<![\w.\-/])\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.]*\w)")


def _numbers(text: str) -> list[str]:
    return NUMBER.findall(text)


def _digits(token: str) -> int:
    mantissa = token.split("e")[0].replace(".", "").lstrip("0")
    return max(1, len(mantissa))


def _matches(token: str, values: np.ndarray) -> bool:
    quoted = float(token)
    shown = np.array([float(f"{v:.{_digits(token)}g}") for v in values])
    return bool(np.any(shown == quoted))


def _file_values(path: Path) -> np.ndarray:
    if path.suffix == ".parquet":
        frame = pd.read_parquet(path)
        numeric = frame.select_dtypes("number").to_numpy(dtype=np.float64).ravel()
        return np.concatenate([numeric[np.isfinite(numeric)], [len(frame)]])
    return np.array([float(t) for t in _numbers(path.read_text())])


def quoted_figures() -> list[tuple[str, str, str]]:
    """(figure, results file, the README line) for every number on a line that links a results file."""
    out = []
    for line in README.splitlines():
        targets = LINK.findall(line)
        if not targets:
            continue
        text = LINK.sub("", line)
        for token in _numbers(text):
            out.extend((token, target, line) for target in targets[-1:])  # the file the sentence cites
    return out


def test_every_figure_the_readme_quotes_is_in_the_results_file_it_cites():
    figures = quoted_figures()
    assert len(figures) >= 10, figures  # the check covers the README's measured claims
    cache = {}
    missing = []
    for token, target, line in figures:
        path = ROOT / target
        assert path.is_file(), f"the README cites {target}, which does not exist"
        values = cache.setdefault(target, _file_values(path))
        if not _matches(token, values):
            missing.append(f"{token} not in {target}: {line.strip()[:120]}")
    assert not missing, "\n".join(missing)


def test_the_check_fails_on_a_wrong_figure():
    values = _file_values(ROOT / "results" / "census.md")
    assert _matches("1871", values) and not _matches("1850", values)
    assert _matches("2e-07", values)


def test_the_readme_is_a_first_page_with_the_commands_ci_runs():
    lines = README.splitlines()
    assert len(lines) <= 130, len(lines)
    ci = (ROOT / ".ci" / "run").read_text()
    test_command = 'python3 -m venv .venv && .venv/bin/pip install -e ".[test,dask]" && .venv/bin/python -m pytest'
    assert test_command in README and test_command in ci
    assert "python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/delens sweep grid --workers 2" in README
    for jargon in ("lens shots", "ladder", "level f", "was 621", "was 8 short"):
        assert not re.search(rf"\b{jargon}\b", README), jargon
    (picture,) = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert (ROOT / picture).is_file()
    for target in re.findall(r"\]\(((?:docs|results)/[^)#\s]+)", README):
        assert (ROOT / target).exists(), target
