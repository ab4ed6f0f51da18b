"""Linear warm-up then cosine annealing, as a multiplicative factor of the base learning rate."""
from __future__ import annotations

import math


def lr_factor(step: int, total_steps: int, warmup_steps: int = 500, warmup_ratio: float = 1 / 3,
              min_ratio: float = 1e-3) -> float:
    """Factor at optimiser step ``step`` (0-based).

    Warm-up rises linearly from ``warmup_ratio`` to 1 over ``warmup_steps``; then a cosine falls from 1 to
    ``min_ratio`` at ``total_steps``.
    """
    if warmup_steps > 0 and step < warmup_steps:
        return warmup_ratio + (1 - warmup_ratio) * step / warmup_steps
    span = max(1, total_steps - warmup_steps)
    progress = min(1.0, (step - warmup_steps) / span)
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))
