"""The project's errors, in one small module: what a user can be told without a traceback.

`NutmonError` is the base: the CLI prints its message and exits 2. `InputFileError` lists every problem
of an input file or command line as `field: message [rule]`; `MessageError` is a payload that is not a
valid message; `RecordingError` a file that cannot be read as a recording.
"""

from __future__ import annotations

__all__ = ["InputFileError", "MessageError", "NutmonError", "RecordingError", "UsageError"]


class NutmonError(Exception):
    """An error the user can act on; the CLI prints it and exits with status 2."""


class InputFileError(NutmonError, ValueError):
    """An input file (spacecraft, scenario) that cannot be used; `problems` lists `field: message [rule]`."""

    def __init__(self, problems: list[str], source: str = "input") -> None:
        self.problems = problems
        self.source = source
        super().__init__(f"{source}: {len(problems)} problem(s):\n  " + "\n  ".join(problems))


class UsageError(InputFileError):
    """Command-line arguments that cannot be used together (or at all)."""


class MessageError(NutmonError, ValueError):
    """A payload that is not a valid message (not UTF-8 JSON, not an object, NaN/Infinity, schema)."""


class RecordingError(NutmonError, RuntimeError):
    """A file that cannot be read as a recording at all."""
