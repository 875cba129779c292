"""Rigs in simulation: the kinematic rig and the MuJoCo rig."""

import importlib.util
import sys
from pathlib import Path

import sim.headless  # noqa: F401  (MUJOCO_GL=egl unless set, before anyone imports mujoco)


def _models_from_checkout() -> None:
    """An install puts ``models/`` inside this package as ``sim.models``; a
    source checkout has it beside ``sim/``. Run from a checkout (tests, the
    scripts), load it from there under the same name."""
    here = Path(__file__).resolve().parent
    beside = here.parent / "models" / "__init__.py"
    if (here / "models").is_dir() or not beside.is_file() or "sim.models" in sys.modules:
        return
    spec = importlib.util.spec_from_file_location(
        "sim.models", beside, submodule_search_locations=[str(beside.parent)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["sim.models"] = module
    spec.loader.exec_module(module)
    globals()["models"] = module  # as importing a subpackage binds it: `import sim.models; sim.models.path`


_models_from_checkout()
