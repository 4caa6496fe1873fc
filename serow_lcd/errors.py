"""The one error type the CLI turns into a one-line message and a non-zero exit."""


class SerowError(Exception):
    """A user-facing error: the message names the file, topic or field and what is wrong."""


class LogError(SerowError):
    """A log that cannot be read or used."""


class ConfigError(SerowError):
    """A robot, scenario or model configuration that cannot be used."""


class SerowWarning(UserWarning):
    """Something the user must know about a result that is still produced (an optimiser that did not converge,
    a fallback taken); the CLI prints it as one ``warning: ...`` line."""
