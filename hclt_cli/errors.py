"""Errors a user can cause.

Each is turned into a one-line message and a non-zero exit at the CLI edge; anything
else that raises is a bug and keeps its traceback.
"""


class HcltError(Exception):
    """Base of every user-facing error; ``str(err)`` is the one line the user sees."""

    exit_code = 2


class InputError(HcltError):
    """A source, box or option the user gave cannot be used."""


class DatasetError(HcltError):
    """A dataset root or sequence does not have a readable layout."""


class ModelError(HcltError):
    """A model is unknown, missing or fails its checksum."""


class ModelMissingError(ModelError):
    """A known model is not present; the message names the command that fetches it."""


class ModelCorruptError(ModelError):
    """A model file is present but truncated or has the wrong sha256."""


class ConfigError(HcltError):
    """An unknown profile, parameter or tracker name, or a value of the wrong type."""


class OutputError(HcltError):
    """An output path cannot be created or written."""


class ClusterError(HcltError):
    """A job on a Ray cluster failed for a reason of the cluster's (a worker lost more
    often than its retries allow); the work finished before it is kept."""

    exit_code = 1


class RunFailed(HcltError):
    """An error (a corrupt frame, a full disk) stopped a run part-way: its outputs are
    closed and kept, and their report says ``failed after N frames``. Exit status 1, so
    that 2 keeps meaning "refused before anything was written"."""

    exit_code = 1


class Interrupted(HcltError):
    """Ctrl-C ended a command that keeps its finished work (an evaluation's completed
    sequences), said as such; the exit status is the shell's 128 + 2."""

    exit_code = 130


class Terminated(HcltError):
    """SIGTERM ended a command that keeps its finished work (an evaluation's completed
    sequences); the exit status is the shell's 128 + 15."""

    exit_code = 143


def first_line(err: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none), for
    the one-line errors hclt prints."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
