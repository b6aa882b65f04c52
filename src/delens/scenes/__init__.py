"""The shipped scene files (package data), found by name: ``scene_path("tables")``."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def names() -> list[str]:
    """Names of the shipped scenes."""
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir() if p.name.endswith(".toml"))


def scene_path(name: str) -> Path:
    """The path of a shipped scene ``name`` (with or without ``.toml``)."""
    stem = name[:-5] if name.endswith(".toml") else name
    resource = resources.files(__name__) / f"{stem}.toml"
    if not resource.is_file():
        raise FileNotFoundError(f"no shipped scene named {name!r} (shipped: {', '.join(names())})")
    return Path(str(resource))
