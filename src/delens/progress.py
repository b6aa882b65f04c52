"""The progress bar class: tqdm's notebook widget in Jupyter when ipywidgets is installed, else
the plain text bar (``tqdm.auto`` would pick the widget without ipywidgets and warn "IProgress
not found"). ``from delens.progress import tqdm``."""

from __future__ import annotations

import sys


def _in_notebook() -> bool:
    shell = sys.modules.get("IPython")
    if shell is None:
        return False
    try:
        ipython = shell.get_ipython()
    except AttributeError:
        return False
    return ipython is not None and "IPKernelApp" in getattr(ipython, "config", {})


def progress_class():
    """``tqdm.notebook.tqdm`` in a Jupyter kernel with ipywidgets importable, else ``tqdm.std.tqdm``."""
    if _in_notebook():
        try:
            import ipywidgets  # noqa: F401
            from tqdm.notebook import tqdm as notebook_tqdm

            return notebook_tqdm
        except ImportError:
            pass
    from tqdm.std import tqdm as plain_tqdm

    return plain_tqdm


def tqdm(*args, **kwargs):
    """A progress bar of :func:`progress_class` (same arguments as ``tqdm.tqdm``)."""
    return progress_class()(*args, **kwargs)
