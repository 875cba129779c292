"""Import first in any module that may load dm_control or render: choose
MuJoCo's headless EGL backend unless the user picked one (``MUJOCO_GL``),
since dm_control and ``mujoco.Renderer`` read it when first imported."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")


def require_mujoco() -> None:
    """Import MuJoCo, which starts the rendering backend ``MUJOCO_GL`` names
    as it loads; call it before the first ``import mujoco`` or dm_control. A
    backend it cannot use (an unknown name; osmesa without libOSMesa, egl
    without libEGL) fails deep inside that import, with a traceback; here it
    is a :class:`~icarl.errors.UserError` that names the variable."""
    try:
        import mujoco  # noqa: F401
    except Exception as err:  # RuntimeError, ImportError or AttributeError, as the backend's loader fails
        from icarl.errors import UserError

        raise UserError(f"MuJoCo cannot start its rendering backend MUJOCO_GL={os.environ['MUJOCO_GL']!r} "
                        f"({type(err).__name__}: {err}); unset MUJOCO_GL for the headless default (egl)") from None
