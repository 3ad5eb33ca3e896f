"""Errors the library raises. Front doors (CLI, operators) turn them into messages.

InputError means the user's input is wrong (CLI exit code 2, an ERROR report in Blender):
its message names the file and the problem. Anything else is a failure while running (exit 1).
"""


class ThermalError(Exception):
    """Base of every error Thermal Twin raises on purpose."""


class InputError(ThermalError):
    """Bad input: a missing or corrupt file, an unknown setting, sizes that do not match."""

    def __init__(self, message: str, path=None):
        self.path = str(path) if path is not None else None
        super().__init__(f"{self.path}: {message}" if self.path else message)


class Cancelled(ThermalError):
    """The user cancelled a long job; everything it changed has been undone."""
