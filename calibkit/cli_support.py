"""Shared command-line conventions of the toolkit's four programs.

Every program (``calibkit``, ``convertkit``, ``fusionkit``, ``evalkit``) reports bad user input as a single line
``PROG: error: MESSAGE`` on stderr and exits with code 2; success exits 0.  Programming errors still raise.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path


class UserError(Exception):
    """Bad input from the user (file, field or argument); shown as one line, exit code 2."""


def run_cli(prog: str, main: Callable[[Sequence[str] | None], int | None], argv: Sequence[str] | None = None) -> int:
    """Run ``main(argv)`` and turn user errors into a one-line message and exit code 2."""
    try:
        code = main(argv)
    except UserError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    return 0 if code is None else int(code)


class ArgumentParser(argparse.ArgumentParser):
    """argparse parser whose usage errors exit with code 2 and one line of text (no usage dump)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_pattern(text: str) -> tuple[int, int]:
    """``--pattern COLSxROWS`` (inner corners, OpenCV's convention) -> ``(cols, rows)``."""
    try:
        cols, rows = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--pattern: expected COLSxROWS inner corners such as 9x6, got {text!r}") from None
    if cols < 2 or rows < 2:
        raise UserError(f"--pattern: a board needs at least 2x2 inner corners, got {text!r}")
    return cols, rows


def _default_file_mode() -> int:
    """The mode a plainly created file gets (0666 less the process umask); mkstemp itself uses 0600."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, _default_file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` (LF line endings kept as given) atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
