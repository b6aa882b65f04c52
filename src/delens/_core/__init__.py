"""The compiled core: numba kernels only (no Python objects inside them).

Layer rule: modules here import numpy, numba, math and each other, nothing else of delens.

numba's on-disk cache checks only the source file of the function it loads, and freezes module
globals into the cached code of other modules; an edit of one core file could then load stale
code in another. So the cache of every kernel here lives in a directory named after the hash of
all of ``_core/``'s source: any edit of the core gives a new directory and a full recompile.
The base directory is ``$DELENS_CACHE_DIR``, else ``$NUMBA_CACHE_DIR``, else
``~/.cache/delens`` (``$XDG_CACHE_HOME/delens``).

The location depends on the source only, not on where the package is installed: numba's own
locators name a cache subdirectory after the absolute path of the source file, so an editable
install and a wheel of the same checkout would each compile and keep their own copy.
:class:`SourceTreeLocator` (a numba cache locator) puts the kernels of a registered source tree
straight into that tree's hashed directory and stamps them with the tree's hash (numba's stamp
is the file's; the tree's is stricter), whatever the install path.

Kernels compile lazily, on first call, and only those a command calls (with their callees):
importing the modules compiles nothing. The first compile of this core source prints one line
(:func:`announce_compile`, once a compile has run for a second) naming what it compiles and its cost.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import os
import sys
import threading
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: numba's unlocked cache files
    fcntl = None

#: LLVM's optimisation level for the kernels (numba's ``NUMBA_OPT``, default 3): level 1 where
#: the process has not chosen one (numba not yet imported, no ``NUMBA_OPT`` and no
#: ``.numba_config.yaml`` in the working directory): the same results bit for bit, a cold compile
#: 10-13 % shorter, speed within the noise (docs/speed.md, "LLVM level 1"). It is set in the
#: environment, so the process's other numba code and its child processes compile at level 1 too.
OPT_LEVEL = "1"
if "numba" not in sys.modules and "NUMBA_OPT" not in os.environ and not Path(".numba_config.yaml").is_file():
    os.environ["NUMBA_OPT"] = OPT_LEVEL

import numba  # noqa: E402
from numba.core import caching, event  # noqa: E402

_HERE = Path(__file__).resolve().parent
#: The kernel modules, in import order (importing them compiles nothing: kernels compile on
#: first call, into the cache directory of this source).
MODULES = (
    "codes",
    "records",
    "langevin",
    "material",
    "arrays",
    "tableau",
    "lens",
    "actuator",
    "rk45",
    "illinois",
    "shots",
    "line_search",
    "newton",
    "continuation",
    "failure",
    "direct",
    "profiles",
    "batch",
    "viscous",
    "viscous_point",
    "viscous_shots",
)


def source_hash() -> str:
    """SHA-256 over every ``.py`` file of the core (names and bytes)."""
    digest = hashlib.sha256()
    for path in sorted(_HERE.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


SOURCE_HASH = source_hash()


def cache_base() -> Path:
    """The directory holding one cache directory per source hash."""
    base = os.environ.get("DELENS_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
    if not base:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "delens"
    return Path(base)


def cache_directory() -> Path:
    """Where the kernels of this core source are cached."""
    return cache_base() / f"core-{SOURCE_HASH[:16]}"


class SourceTreeLocator(caching._CacheLocator):
    """numba cache locator for the kernels of a registered source tree (:func:`kernel_cache`):
    the tree's hashed cache directory, with the tree's hash as the source stamp, independent of
    the install path. Other functions are left to numba's own locators."""

    #: resolved source directory -> (cache directory, source hash)
    trees: dict[str, tuple[Path, str]] = {}

    def __init__(self, py_func, py_file, directory: Path, stamp: str):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(directory)
        self._stamp = stamp

    def get_cache_path(self):
        return self._cache_path

    def get_source_stamp(self):
        return self._stamp

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        tree = cls.trees.get(str(Path(py_file).resolve().parent))
        if tree is None:
            return None
        locator = cls(py_func, py_file, *tree)
        try:
            locator.ensure_cache_path()
        except OSError:  # not writable: numba's next locator decides
            return None
        return locator


def _cache_lock(cache_file):
    """An exclusive lock on the cache directory of ``cache_file`` (a numba ``IndexDataCacheFile``)
    if it is one of :class:`SourceTreeLocator`'s, else no lock."""
    if fcntl is None or cache_file._cache_path not in {str(directory) for directory, _ in SourceTreeLocator.trees.values()}:
        return contextlib.nullcontext()
    return _locked(Path(cache_file._cache_path) / ".delens-cache.lock")


@contextlib.contextmanager
def _locked(path: Path):
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _save_locked(self, key, data):
    """numba's index-then-data save as one step: two processes saving different signatures of one
    kernel at once both took the first free data file name, so one signature's index entry
    pointed at the other's machine code (numba issues 4807, 10128; seen as heap corruption)."""
    with _cache_lock(self):
        return _NUMBA_SAVE(self, key, data)


def _load_locked(self, key):
    """numba's index-then-data load, never between another process's index and data writes."""
    with _cache_lock(self):
        return _NUMBA_LOAD(self, key)


_NUMBA_SAVE = caching.IndexDataCacheFile.save
_NUMBA_LOAD = caching.IndexDataCacheFile.load


@contextlib.contextmanager
def kernel_cache(source_directory: Path, directory: Path, stamp: str):
    """Cache the kernels of ``source_directory`` decorated inside this block (and any decorated
    later) in ``directory``, stamped ``stamp``, wherever the package is installed."""
    SourceTreeLocator.trees[str(Path(source_directory).resolve())] = (Path(directory), stamp)
    if SourceTreeLocator not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, SourceTreeLocator)
    caching.IndexDataCacheFile.save = _save_locked
    caching.IndexDataCacheFile.load = _load_locked
    previous = numba.config.CACHE_DIR
    # numba reads CACHE_DIR when a kernel is decorated: the fallback if NUMBA_CACHE_LOCATOR_CLASSES
    # overrides the locators (then the subdirectory depends on the install path again)
    numba.config.CACHE_DIR = str(directory)
    try:
        yield
    finally:
        numba.config.CACHE_DIR = previous


#: What a cold compile starting at an entry kernel compiles, its CPU seconds on the idle 2-core
#: machine and from which cache (measured by ``benchmarks/compile_cost.py``, docs/speed.md), by
#: kernel name; the optics add theirs (``delens.optics``). A command's first top-level compile
#: names it.
COMPILE_ESTIMATES = {
    "failure_batch": ("the failure search", 60, "from an empty cache"),
    "equilibrium_kernel": ("the equilibrium solve", 20, "from an empty cache, 2 s after a sweep"),
}


#: Seconds a top-level compile of a delens kernel runs before the notice is printed
#: (``$DELENS_COMPILE_NOTICE_AFTER``): quick compiles stay silent. A kernel without an estimate
#: waits ``UNNAMED_FACTOR`` times longer, so that a small kernel compiled first (a material
#: check) does not take the one notice of the compile that follows it.
NOTICE_AFTER = float(os.environ.get("DELENS_COMPILE_NOTICE_AFTER", "1.0"))
UNNAMED_FACTOR = 5.0


class _CompileNotice(event.Listener):
    """Prints one line to stderr, once per process, when a top-level compile of a delens kernel
    has run for :data:`NOTICE_AFTER` seconds (a cold cache)."""

    def __init__(self):
        self.depth = 0
        self.done = False
        self.timer = None

    def on_start(self, ev):
        self.depth += 1
        if self.done or self.depth > 1:
            return
        function = ev.data["dispatcher"].py_func
        if function.__module__.startswith("delens."):
            wait = NOTICE_AFTER * (1.0 if function.__name__ in COMPILE_ESTIMATES else UNNAMED_FACTOR)
            self.timer = threading.Timer(wait, self._announce, args=(function.__name__,))
            self.timer.daemon = True
            self.timer.start()

    def _announce(self, name):
        self.done = True
        announce_compile(name)

    def on_end(self, ev):
        self.depth -= 1
        if self.depth == 0 and self.timer is not None:
            self.timer.cancel()
            self.timer = None


def announce_compile(name: str) -> None:
    """The one-line cold-cache notice."""
    what, seconds, condition = COMPILE_ESTIMATES.get(name, (f"{name} and the kernels it calls", None, ""))
    cost = (
        f"about {seconds:.0f} s of CPU time on an idle machine {condition}, longer on a busy one" if seconds else "up to a minute"
    )
    print(
        f"delens: compiling {what} (first use of this source: {cost}; cached in {cache_base()} for later runs)",
        file=sys.stderr,
        flush=True,
    )


def _import_kernels() -> None:
    with kernel_cache(_HERE, cache_directory(), SOURCE_HASH):
        for name in MODULES:
            importlib.import_module(f"{__name__}.{name}")


event.register("numba:compile", _CompileNotice())
_import_kernels()
