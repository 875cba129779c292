"""Errors that are the user's to fix: the CLI prints them on one line and exits 2."""


class UserError(Exception):
    """Bad input (flags, files, devices); the message names the problem."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the problem.
    (Here, not in ``icarl.config``, which brings in numba: the ``icarl``
    command imports this before anything heavy, so that a Ctrl-C during
    the heavy imports is caught.)"""
