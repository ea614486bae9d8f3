"""The one exception type the CLI turns into a one-line message and exit code 2."""

from data_tools.config import ConfigError


class VelnetError(ValueError):
    """Bad input or state that a user can fix; the message names the problem."""


USER_ERRORS = (VelnetError, ConfigError)
EXIT_USAGE = 2  # the exit code of a one-line error
