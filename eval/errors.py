"""The user-input error of the evaluation package."""
from __future__ import annotations

from calibkit.cli_support import UserError


class EvalInputError(UserError, ValueError):
    """Malformed submission, ground truth or configuration; the message names the file, sample, box and field."""
