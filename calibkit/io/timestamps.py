"""``timestamps.txt`` of KITTI-360 and Dur360BEV: one ``YYYY-MM-DD HH:MM:SS.nnnnnnnnn`` line (UTC) per frame, an
empty line for a dropped frame."""
from __future__ import annotations

import calendar
import re

TIMESTAMP = re.compile(r"^(\d{4}-\d{2}-\d{2})[ _tT](\d{2}):(\d{2}):(\d{2})(?:\.(\d{1,9}))?$")


def parse_timestamps(text: str, path) -> list[int | None]:
    """Microseconds since the epoch per line (frame); None for an empty line. ValueError naming ``path`` and the
    line for anything else."""
    out: list[int | None] = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            out.append(None)
            continue
        match = TIMESTAMP.match(line)
        if not match:
            raise ValueError(f"{path}:{number}: not a timestamp 'YYYY-MM-DD HH:MM:SS.nnnnnnnnn': {line[:40]!r}")
        date, hours, minutes, seconds, fraction = match.groups()
        year, month, day = (int(v) for v in date.split("-"))
        whole = calendar.timegm((year, month, day, int(hours), int(minutes), int(seconds), 0, 0, 0))
        out.append(whole * 1_000_000 + int((fraction or "0").ljust(9, "0")) // 1000)
    return out
