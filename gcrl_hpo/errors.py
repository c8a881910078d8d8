"""The project's base error: every error a user can fix derives from it, and the CLI prints it without a traceback."""


class GcrlHpoError(Exception):
    """An error whose message names the problem and the fix; the CLI prints it and exits with code 2."""
