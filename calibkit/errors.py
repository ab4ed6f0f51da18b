"""Errors raised for bad calibration input."""
from calibkit.cli_support import UserError


class CalibrationError(UserError, ValueError):
    """A calibration file or parameter set is malformed; the message names the file, line and field."""
