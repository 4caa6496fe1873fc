"""The one error type the CLI turns into a one-line message and a non-zero exit, and the one warning type."""


class SerowError(Exception):
    """A user-facing error: the message names the file, topic or field and what is wrong."""


class LogError(SerowError):
    """A log that cannot be read or used."""


class ConfigError(SerowError):
    """A robot, scenario or model configuration that cannot be used."""


class OutputError(SerowError):
    """An output path that cannot be written (exists as the wrong kind, unwritable, read-only file system)."""


class SerowWarning(UserWarning):
    """Something the user must know about a result that is still produced (an optional topic skipped, an
    optimiser that did not converge, a fallback taken); the CLI prints it as one ``warning: ...`` line."""


def print_warnings(warnings) -> None:
    """Print each warning (e.g. a log's ``meta["warnings"]``) once to stderr as ``warning: ...``."""
    import sys

    for w in dict.fromkeys(warnings or ()):
        print(f"warning: {w}", file=sys.stderr)
