"""Errors the CLI prints on one line: the user's to fix (exit 2), and the
machine's (exit 1)."""

import errno

USERS_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.ENAMETOOLONG, errno.ENOENT, errno.ENOTDIR,
                          errno.EISDIR, errno.ELOOP})
"""The errors of a path that are the user's to fix (bad input, exit 2), not
the machine's (a full disk, a failing one): its permissions, a name too
long, a folder missing or in the way."""


class UserError(Exception):
    """Bad input (flags, files, devices); the message names the problem."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the problem.
    (Here, not in ``icarl.config``, which brings in numba: the ``icarl``
    command imports this before anything heavy, so that a Ctrl-C during
    the heavy imports is caught.)"""


class MachineError(Exception):
    """A failure of the machine's, not the input's (a worker process killed
    by the out-of-memory killer); the message says what was kept."""
