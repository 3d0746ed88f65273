"""Errors a user can fix: the CLI prints them as one line and exits with code 2."""


class UserError(ValueError):
    """Bad input from the user (a scene, an option, a file); the message says what and why."""


class RunFailed(RuntimeError):
    """A run that cannot go on without changing its result (a stalled worker); exit code 1
    with this one line, never a silently different answer."""
