"""Separate kernels (``delens._core.linking``): compiled once, called by symbol, reloaded with a
cached caller (issue 25, item 1: the cold compile)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from delens._core.linking import BY_SYMBOL

pytestmark = pytest.mark.skipif(not BY_SYMBOL, reason="numba < 0.63: no reload hook, separate kernels are linked")

#: A toy kernel module: ``leaf`` separate, ``middle`` and ``top`` ordinary kernels above it.
MODULE = textwrap.dedent(
    """
    import numba
    from delens._core.codes import Condition
    from delens._core.linking import separate

    jit = numba.njit(cache=True, nogil=True, error_model="numpy")


    @separate(cache=True, nogil=True, error_model="numpy")
    def leaf(condition, scale, a):
        total = 0.0
        for i in range(a.shape[0]):
            a[i] += scale
            total += a[i]
        if condition == Condition.NONE:
            total += 100.0
        return total, a[0]


    @jit
    def middle(a):
        total, first = leaf(0, 1.0, a)
        return total + first


    @jit
    def top(a):
        return middle(a) + leaf(Condition.NONE, 2.0, a)[0]


    @jit
    def over_middle(a):  # compiled after middle is cached: links middle's loaded library
        return middle(a) * 2.0


    @jit
    def unrelated(x):
        return x + 1.0


    @jit
    def linked_leaf(a):  # leaf's constant 100.0 in an ordinary kernel: the control
        return a[0] + 100.0


    @jit
    def control(a):
        return linked_leaf(a) * 3.0
    """
)

#: One process: optionally compile ``unrelated`` first (shifts numba's per-process function
#: numbering), then ``leaf`` alone or ``top``; prints the result and the cache hits.
PROBE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import toykernels as t
    if "shift" in sys.argv:
        for k in range(5):
            t.unrelated(float(k))
    a = np.ones(4)
    value = t.leaf(0, 1.0, a)[0] if "leaf" in sys.argv else t.over_middle(a) if "over" in sys.argv else t.top(a)
    print(json.dumps({"value": value, "a": a.tolist(), "leaf_signatures": len(t.leaf.signatures),
                      "hits": {k: sum(getattr(t, k).stats.cache_hits.values()) for k in ("leaf", "top")}}))
    """
)


def _run(directory: Path, *args: str) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(directory), os.environ.get("PYTHONPATH", "")]))
    env["NUMBA_CACHE_DIR"] = str(directory / "cache")
    env.pop("DELENS_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-c", PROBE, *args], env=env, capture_output=True, text=True, cwd=directory)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _toy(tmp_path: Path) -> Path:
    (tmp_path / "toykernels.py").write_text(MODULE)
    return tmp_path


# a = ones(4): middle adds 1 (sum 8, first 2: 10), then top's leaf adds 2 (sum 16 + 100 for NONE)
EXPECTED = {"value": 126.0, "a": [4.0] * 4}


def test_a_separate_kernel_is_called_not_linked(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(_toy(tmp_path)))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    import toykernels as t

    a = np.ones(4)
    assert t.top(a) == EXPECTED["value"] and a.tolist() == EXPECTED["a"]
    # a literal 0 and an IntEnum member both reach the one int64 overload
    assert len(t.leaf.signatures) == 1 and str(t.leaf.signatures[0][0]) == "int64"
    for caller in (t.middle, t.top):
        code = caller.overloads[caller.signatures[0]].library.get_llvm_str()
        assert "delens.separate.toykernels.leaf." in code  # called by its symbol
        assert "1.000000e+02" not in code  # leaf's code (its constant 100.0) is not in the caller
    # an ordinary kernel's code is linked into its caller: the check above would see it
    assert t.control(np.zeros(1)) == 300.0
    assert "1.000000e+02" in t.control.overloads[t.control.signatures[0]].library.get_llvm_str()


@pytest.mark.slow  # fresh processes, each compiling the toy kernels
def test_a_cached_caller_reloads_its_separate_callees(tmp_path):
    directory = _toy(tmp_path)
    first = _run(directory)
    second = _run(directory)
    assert {k: first[k] for k in EXPECTED} == EXPECTED == {k: second[k] for k in EXPECTED}
    assert first["hits"] == {"leaf": 0, "top": 0}
    assert second["hits"] == {"leaf": 1, "top": 1}  # top from the cache, leaf loaded before it


@pytest.mark.slow  # fresh processes, each compiling the toy kernels
def test_the_call_does_not_depend_on_the_compiling_process(tmp_path):
    """numba names a compiled function with a per-process number: a cached caller calling that
    name would fail (LLVM cannot resolve it) once another process has recompiled the callee (two
    workers compiling from one empty cache). The symbol names the kernel and its types only."""
    directory = _toy(tmp_path)
    _run(directory)  # top and leaf cached
    for path in (directory / "cache").rglob("toykernels.leaf-*"):
        path.unlink()
    recompiled = _run(directory, "leaf", "shift")  # leaf alone, under another number
    assert recompiled["hits"]["leaf"] == 0
    again = _run(directory)  # top from the cache, with the new leaf
    assert again["hits"] == {"leaf": 1, "top": 1}
    assert {k: again[k] for k in EXPECTED} == EXPECTED


@pytest.mark.slow  # fresh processes, each compiling the toy kernels
def test_a_caller_of_a_cached_kernel_reloads_the_separate_kernels_it_calls(tmp_path):
    """``over_middle`` compiled in a process that loads ``middle`` from the cache: its code calls
    ``leaf`` by symbol through ``middle``'s, so it must reload ``leaf`` when it is loaded (numba's
    loaded library had no reload hooks: the call was to an unbound symbol, a segfault)."""
    directory = _toy(tmp_path)
    _run(directory)  # middle, top and leaf cached
    compiled = _run(directory, "over")  # over_middle compiled over the cached middle
    loaded = _run(directory, "over")  # over_middle from the cache, leaf reloaded first
    assert compiled["value"] == loaded["value"] == 20.0  # ones(4) + 1: sum 8, first 2; twice
    assert loaded["a"] == [2.0] * 4


def test_a_plain_kernel_is_compiled_once_for_literals_and_enum_codes():
    """``linking.plain``: called from kernels with the literals 0 and 1 and an IntEnum code, the
    kernel is compiled once, for ``int64`` (numba's own dispatcher compiles three copies), with
    the values of each call."""
    from delens._core.codes import Condition
    from delens._core.linking import plain

    @plain(nogil=True, error_model="numpy")
    def code_plus(code, x):
        return code + x

    @plain(nogil=True, error_model="numpy")
    def caller(x):
        return code_plus(0, x) + 10.0 * code_plus(1, x) + 100.0 * code_plus(Condition.NONE, x)

    assert caller(0.5) == 0.5 + 10.0 * 1.5 + 100.0 * (int(Condition.NONE) + 0.5)
    assert [str(s[0]) for s in code_plus.signatures] == ["int64"]
