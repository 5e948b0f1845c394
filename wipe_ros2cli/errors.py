"""The one exception type the ``ros2`` command turns into a one-line error and a non-zero exit."""


class CliError(Exception):
    """A user-facing error: bad arguments, bad YAML, unknown type or field, absent service..."""
