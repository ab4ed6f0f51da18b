"""JSON objects whose keys are unique: Python's ``json`` keeps the last of a repeated key silently."""
from __future__ import annotations

from collections import Counter


def unique_keys(pairs: list[tuple[str, object]]) -> dict:
    """``object_pairs_hook`` for ``json.loads``: the object, or ValueError naming the first repeated key."""
    document = dict(pairs)
    if len(document) < len(pairs):
        counts = Counter(key for key, _value in pairs)
        raise ValueError(f"key {next(k for k, n in counts.items() if n > 1)!r} appears twice in one object")
    return document
