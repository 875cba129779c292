"""The MJCF models of the rig. This folder installs as the package
``sim.models``, so an installed ``icarl`` finds the files wherever it runs."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def path(name: str) -> Path:
    """Filesystem path of the model file ``name`` (e.g. ``truck_trailer.xml``)."""
    found = resources.files(__name__) / name
    if not found.is_file():
        raise FileNotFoundError(f"no model {name!r} in {resources.files(__name__)}")
    return Path(str(found))
