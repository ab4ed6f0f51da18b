"""Shared command-line conventions of the toolkit's four programs.

Every program (``calibkit``, ``convertkit``, ``fusionkit``, ``evalkit``) reports bad user input as a single line
``PROG: error: MESSAGE`` on stderr and exits with code 2; success exits 0.  An output that cannot be written
(read-only folder, full disk, no permission) is such an error, naming the path; a reader that closes the output pipe
early (``| head``) ends the program quietly with code 1.  Programming errors still raise.
"""
from __future__ import annotations

import argparse
import errno
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path


class UserError(Exception):
    """Bad input from the user (file, field or argument); shown as one line, exit code 2."""


# What the file system answers when an output cannot be written: the user's environment, not a program error.
OUTPUT_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


class OutputError(OSError):
    """An output file that cannot be written, whatever the reason (also a folder in its place, or a parent that is a
    file or cannot be created); ``filename`` is the output's path."""


def one_line(text: str) -> str:
    """``text`` with its lines joined, so that a message always takes one line."""
    return " ".join(line.strip() for line in str(text).splitlines() if line.strip())


def run_cli(prog: str, main: Callable[[Sequence[str] | None], int | None], argv: Sequence[str] | None = None) -> int:
    """Run ``main(argv)`` and turn user errors (and unwritable outputs) into a one-line message and exit code 2."""
    try:
        code = main(argv)
        sys.stdout.flush()               # a closed pipe is found here, not at interpreter exit
    except UserError as error:
        print(f"{prog}: error: {one_line(error)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # nothing more reaches the closed pipe
        return 1
    except OSError as error:
        if not isinstance(error, OutputError) and (error.errno not in OUTPUT_ERRNOS or error.filename is None):
            raise
        print(f"{prog}: error: {error.filename}: cannot write ({error.strerror})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    return 0 if code is None else int(code)


def check_writable_folder(folder: str | os.PathLike, what: str) -> None:
    """Create ``folder`` if needed and write (then remove) a probe file in it, so that an output that cannot be
    written stops a program before its work rather than at its end; UserError naming the folder and ``what`` it
    is for."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder) as probe:
            probe.write(b"\0")
            probe.flush()
            os.fsync(probe.fileno())
    except OSError as error:
        raise UserError(f"{folder}: cannot write the {what} ({error.strerror})") from None


def toolkit_version() -> str:
    """The installed ga-hf-toolkit version (``0+unknown`` when run from a source tree that is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ga-hf-toolkit")
    except PackageNotFoundError:
        return "0+unknown"


class ArgumentParser(argparse.ArgumentParser):
    """argparse parser whose usage errors exit with code 2 and one line of text (no usage dump); a top-level
    parser (``prog`` without a space) has ``--version``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if " " not in self.prog:
            self.add_argument("--version", action="version", version=f"{self.prog} {toolkit_version()}")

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
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename; a failing write is an
    :class:`OutputError` naming ``path`` itself (not the temporary file)."""
    atomic_write_files({path: data})


def atomic_write_files(files: dict[str | os.PathLike, bytes]) -> None:
    """Write each ``path: data`` through a temporary file in its folder, and rename them only once all are written,
    so that a full disk or a failing write leaves every earlier file as it was (and no temporary file); a failure is
    an :class:`OutputError` naming the output's own path."""
    written: list[tuple[str, Path]] = []
    try:
        for path, data in files.items():
            written.append((_written_temporary(Path(path), data), Path(path)))
        for tmp, path in written:
            _as_output(path, os.replace, tmp, path)
    finally:
        for tmp, _path in written:
            Path(tmp).unlink(missing_ok=True)


def _as_output(path: Path, function, *args):
    """``function(*args)``, an OSError becoming an :class:`OutputError` naming ``path``."""
    try:
        return function(*args)
    except OSError as error:
        raise OutputError(error.errno, error.strerror, str(path)) from None


def _written_temporary(path: Path, data: bytes) -> str:
    """A temporary file beside ``path`` holding ``data`` (mode as a plainly created file); its name."""
    if path.is_dir():
        raise OutputError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
    _as_output(path, path.parent.mkdir, 0o777, True, True)
    fd, tmp = _as_output(path, tempfile.mkstemp, ".tmp", f".{path.name}.", str(path.parent))
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, _default_file_mode())
    except BaseException as error:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise OutputError(error.errno, error.strerror, str(path)) from None
        raise
    return tmp


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` (LF line endings kept as given) atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
