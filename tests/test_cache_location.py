"""The kernels' cache is keyed to the source, not to the install path (issue 25, item 1)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import delens._core as core

SOURCE = Path(core.__file__).resolve().parents[1]

PROBE = """
import json
from delens._core import cache_directory
from delens._core.material import gent_stresses
gent_stresses(2.0, 2.0, 0.0)
stats = gent_stresses.stats
print(json.dumps({"path": stats.cache_path, "directory": str(cache_directory()),
                  "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


def _install_copy(target: Path) -> Path:
    """A copy of the package at another path, with fresh modification times (as an install)."""
    shutil.copytree(SOURCE, target / "delens", copy_function=shutil.copyfile, ignore=shutil.ignore_patterns("__pycache__"))
    return target


def _probe(site: Path, cache: Path) -> tuple[dict, str]:
    env = dict(os.environ, PYTHONPATH=str(site), DELENS_CACHE_DIR=str(cache), DELENS_COMPILE_NOTICE_AFTER="0")
    env.pop("NUMBA_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True, cwd=site)
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def test_two_installs_of_one_source_share_the_compiled_code(tmp_path):
    cache = tmp_path / "cache"
    first, first_err = _probe(_install_copy(tmp_path / "a"), cache)
    second, second_err = _probe(_install_copy(tmp_path / "b"), cache)
    assert first["directory"] == second["directory"] == str(cache / f"core-{core.SOURCE_HASH[:16]}")
    assert first["path"] == second["path"] == first["directory"]  # no subdirectory named after the install path
    assert (first["misses"], first["hits"]) == (1, 0)
    assert (second["misses"], second["hits"]) == (0, 1)
    # the cold compile says so, once (naming the first kernel compiled); the warm load is silent
    assert first_err.count("delens: compiling ") == 1
    assert "compiling" not in second_err


def test_the_locator_claims_only_registered_trees(tmp_path):
    module = tmp_path / "elsewhere.py"
    module.write_text("def f():\n    return 1\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import elsewhere
    finally:
        sys.path.remove(str(tmp_path))
    assert core.SourceTreeLocator.from_function(elsewhere.f, str(module)) is None
    locator = core.SourceTreeLocator.from_function(core.material.gent_stresses.py_func, core.material.__file__)
    assert locator.get_cache_path() == str(core.cache_directory())
    assert locator.get_source_stamp() == core.SOURCE_HASH


def test_two_saves_at_once_of_two_signatures_keep_each_its_own_code(tmp_path, monkeypatch):
    """numba saves an index, then a data file named after the first free number: two processes
    compiling two signatures of one kernel at once both took number 1, and one signature's entry
    then pointed at the other's code. Under delens's cache lock the saves take turns. (Threads
    stand for the processes: on Linux a flock taken through two open() calls excludes also within
    one process.)"""
    import threading
    import time

    from numba.core import caching

    directory = tmp_path / "core-test"
    directory.mkdir()
    monkeypatch.setitem(core.SourceTreeLocator.trees, str(tmp_path / "tree"), (directory, "stamp"))
    read_index = caching.IndexDataCacheFile._load_index

    def slow_read(self):  # both saves read the index before either writes it
        overloads = read_index(self)
        time.sleep(0.3)
        return overloads

    monkeypatch.setattr(caching.IndexDataCacheFile, "_load_index", slow_read)
    files = [caching.IndexDataCacheFile(str(directory), "kernel-1", "stamp") for _ in range(2)]
    saves = [threading.Thread(target=f.save, args=(key, code)) for f, key, code in zip(files, ("a", "b"), ("code a", "code b"))]
    for save in saves:
        save.start()
    for save in saves:
        save.join()
    assert caching.IndexDataCacheFile.save is core._save_locked
    assert [files[0].load("a"), files[1].load("b")] == ["code a", "code b"]
    assert sorted(p.name for p in directory.glob("*.nbc")) == ["kernel-1.1.nbc", "kernel-1.2.nbc"]
