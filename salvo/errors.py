"""Exceptions for misuse and bad input; expected planning failures are statuses, not exceptions."""


class SalvoError(Exception):
    """Base of every error salvo reports to a user in one line (CLI exit code 2)."""


class ScenarioError(SalvoError):
    """A scenario file is malformed or describes an impossible problem.

    The message names the file, the field and the offending value.
    """

    def __init__(self, path: str, field: str, message: str):
        self.path = str(path)
        self.field = field
        super().__init__(f"{self.path}: {field}: {message}")
