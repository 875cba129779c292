"""Import first in any module that may load dm_control or render: choose
MuJoCo's headless EGL backend unless the user picked one (``MUJOCO_GL``),
since dm_control and ``mujoco.Renderer`` read it when first imported."""

import os

_CHOSEN_BY_USER = "MUJOCO_GL" in os.environ
os.environ.setdefault("MUJOCO_GL", "egl")


def require_mujoco() -> None:
    """Import MuJoCo and dm_control's renderer, which start the rendering
    backend ``MUJOCO_GL`` names as they load; call it before the first
    ``import mujoco`` or dm_control. A backend either cannot use (an unknown
    name, or one MuJoCo takes and dm_control does not, such as ``EGL``;
    osmesa without libOSMesa, egl without libEGL) fails deep inside that
    import, with a traceback; here it is a :class:`~icarl.errors.UserError`
    that names the variable."""
    try:
        import mujoco  # noqa: F401
        import dm_control.mujoco  # noqa: F401  (its renderer reads MUJOCO_GL by rules of its own)
    except Exception as err:  # RuntimeError, ImportError or AttributeError, as the backend's loader fails
        from icarl.errors import UserError

        advice = ("unset MUJOCO_GL for the headless default (egl)" if _CHOSEN_BY_USER else
                  "set MUJOCO_GL to a backend this machine has (osmesa needs libOSMesa, glfw a display)")
        raise UserError(f"MuJoCo cannot start its rendering backend MUJOCO_GL={os.environ['MUJOCO_GL']!r} "
                        f"({type(err).__name__}: {err}); {advice}") from None
