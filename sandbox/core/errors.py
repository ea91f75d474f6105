"""The two kinds of failure a user can meet, each with its own exit code.

* :class:`InputError` (exit 2): the scene or the command line is wrong. Raised before
  anything runs or is written; the message is one line naming where, what and what is allowed.
* :class:`NumericalError` (exit 3): the integration broke at run time (NaN, discs escaping
  the box, runaway overlap or energy). Raised by the guards; carries diagnostics.
"""

from __future__ import annotations

EXIT_INPUT = 2
EXIT_NUMERICAL = 3


class InputError(ValueError):
    """Bad scene file, bad field value or bad option. The message is a single line."""


class NumericalError(RuntimeError):
    """A run-time guard tripped: the numbers can no longer be trusted.

    ``diagnostics`` is a JSON-serialisable dict (which guard, when, the offending values,
    the setting to change) that the run writes into its summary.
    """

    def __init__(self, message: str, diagnostics: dict | None = None):
        super().__init__(message)
        self.diagnostics = diagnostics or {}
