"""OCamCalib ``calib_results.txt``: tolerant reader and writer (full precision or the exact legacy layout).

The reader follows the C reference (``get_ocam_model``): lines starting with ``#`` and blank lines are skipped,
the five data lines are positional, and each polynomial's length is the first token of its line.  CRLF line
endings, extra blank lines and header spelling variants are accepted.
"""
from __future__ import annotations

import math
from pathlib import Path

from calibkit.errors import CalibrationError
from calibkit.models.ocam import OCam

HEADERS = (
    "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). These are used by cam2world",
    "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). These are used by "
    "world2cam",
    '#center: "row" and "column", starting from 0 (C convention)',
    '#affine parameters "c", "d", "e"',
    '#image size: "height" and "width"',
)
FIELDS = ("ss", "invpol", "center", "affine", "image size")


def looks_like_ocam(text: str) -> bool:
    return "ocam_model" in text or "cam2world" in text or text.lstrip().startswith("#polynomial")


def parse_ocam(text: str, path: str = "<text>") -> OCam:
    """Parse the text of a ``calib_results.txt``; errors name the file, line and field."""
    data = []
    for number, line in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            data.append((number, stripped.split()))
    if len(data) < 5:
        missing = FIELDS[len(data)]
        raise CalibrationError(f"{path}: truncated: the {missing} line is missing ({len(data)} of 5 data lines)")

    def numbers(index, count=None):
        number, tokens = data[index]
        field = FIELDS[index]
        try:
            values = [float(token) for token in tokens]
        except ValueError:
            raise CalibrationError(f"{path}:{number}: {field}: not a number in {' '.join(tokens)!r}") from None
        if not all(math.isfinite(value) for value in values):
            raise CalibrationError(f"{path}:{number}: {field}: NaN or infinite value")
        if count is None:  # polynomial: first token is the coefficient count
            if not values or values[0] != int(values[0]) or int(values[0]) != len(values) - 1:
                raise CalibrationError(f"{path}:{number}: {field}: the count {tokens[0] if tokens else '?'} "
                                       f"does not match the {max(len(values) - 1, 0)} coefficients on the line")
            return values[1:]
        if len(values) != count:
            raise CalibrationError(f"{path}:{number}: {field}: expected {count} numbers, got {len(values)}")
        return values

    ss, invpol = numbers(0), numbers(1)
    xc, yc = numbers(2, 2)
    c, d, e = numbers(3, 3)
    height, width = numbers(4, 2)
    if height != int(height) or width != int(width) or height <= 0 or width <= 0:
        raise CalibrationError(f"{path}:{data[4][0]}: image size: expected positive integers, got "
                               f"{' '.join(data[4][1])}")
    try:
        return OCam(ss=tuple(ss), invpol=tuple(invpol), xc=xc, yc=yc, c=c, d=d, e=e, width=int(width),
                    height=int(height))
    except CalibrationError as error:
        line = data[0][0] if str(error).startswith("ss") else data[3][0]
        raise CalibrationError(f"{path}:{line}: {error}") from None


def format_ocam(model: OCam, legacy: bool = False) -> str:
    """The file text. ``legacy`` reproduces OCamCalib's printf layout (``%e``/``%f``) byte for byte; the default
    writes every number with ``%.17g`` so that parse -> write -> parse is exact.  LF line endings."""
    if legacy:
        ss = f"{len(model.ss)} " + "".join(f"{a:e} " for a in model.ss)
        invpol = f"{len(model.invpol)} " + "".join(f"{p:f} " for p in model.invpol)
        center = f"{model.xc:f} {model.yc:f}"
        affine = f"{model.c:f} {model.d:f} {model.e:f}"
    else:
        ss = f"{len(model.ss)} " + "".join(f"{a:.17g} " for a in model.ss)
        invpol = f"{len(model.invpol)} " + "".join(f"{p:.17g} " for p in model.invpol)
        center = f"{model.xc:.17g} {model.yc:.17g}"
        affine = f"{model.c:.17g} {model.d:.17g} {model.e:.17g}"
    size = f"{model.height} {model.width}"
    lines = [line for pair in zip(HEADERS, (ss, invpol, center, affine, size)) for line in pair]
    return "".join(line + "\n\n" for line in lines)  # the toolbox follows every line with an empty one


def read_ocam(path) -> OCam:
    return parse_ocam(Path(path).read_text(encoding="utf-8", errors="replace"), str(path))
