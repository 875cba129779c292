"""Import first in any module that may load dm_control or render: choose
MuJoCo's headless EGL backend unless the user picked one (``MUJOCO_GL``),
since dm_control and ``mujoco.Renderer`` read it when first imported."""

import os
import warnings

_CHOSEN_BY_USER = "MUJOCO_GL" in os.environ
os.environ.setdefault("MUJOCO_GL", "egl")


def require_mujoco(rendering: bool = False) -> None:
    """Import MuJoCo and dm_control's renderer, which start the rendering
    backend ``MUJOCO_GL`` names as they load; call it before the first
    ``import mujoco`` or dm_control. A backend either cannot use (an unknown
    name, or one MuJoCo takes and dm_control does not, such as ``EGL``;
    egl without libEGL) fails deep inside that
    import, with a traceback; here it is a :class:`~icarl.errors.UserError`
    that names the variable (``rendering``: for a command that must render,
    whose advice is not to turn rendering off)."""
    try:
        with warnings.catch_warnings():  # glfw's warning of no display: the rig needs none, and render says so
            warnings.filterwarnings("ignore", module="glfw")
            import mujoco  # noqa: F401
            import dm_control.mujoco  # noqa: F401  (its renderer reads MUJOCO_GL by rules of its own)
    except Exception as err:  # RuntimeError, ImportError or AttributeError, as the backend's loader fails
        from icarl.errors import UserError

        raise UserError(f"MuJoCo cannot start its rendering backend MUJOCO_GL={os.environ['MUJOCO_GL']!r} "
                        f"({type(err).__name__}: {err}); {backend_advice(rendering)}") from None


def backend_advice(rendering: bool = False) -> str:
    """What to set ``MUJOCO_GL`` to when its backend fails (``rendering``:
    for a command that must render, so not to turn rendering off)."""
    value = os.environ.get("MUJOCO_GL", "")
    if value.lower() in ("disable", "disabled", "off", "false", "0"):
        return "rendering needs a backend: unset MUJOCO_GL for the headless default (egl)"
    without = "" if rendering else ", or MUJOCO_GL=disable to run the rig without rendering"
    if value == "egl":
        return f"set MUJOCO_GL=osmesa (it needs libOSMesa){without}"
    if _CHOSEN_BY_USER:
        return f"unset MUJOCO_GL for the headless default (egl){without}"
    return "set MUJOCO_GL to a backend this machine has"
