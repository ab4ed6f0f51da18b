"""Circle NMS: greedy suppression by squared BEV centre distance (CenterPoint's default, no IoU op needed)."""
from __future__ import annotations

import numpy as np
import torch


def circle_nms(centres: torch.Tensor, scores: torch.Tensor, threshold: float, max_keep: int | None = None) -> torch.Tensor:
    """Indices of kept boxes, best first.

    A box is suppressed when its squared centre distance to an already kept, higher-scoring box is ``<= threshold``
    (the threshold is compared with the *squared* distance, as in CenterPoint).

    Args:
        centres: ``[K, 2]`` BEV centres; scores: ``[K]``.
    """
    order = torch.argsort(scores, descending=True, stable=True)
    xy = centres[order].detach().double().cpu().numpy()
    distance = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
    suppressed = np.zeros(len(xy), dtype=bool)
    kept = []
    for i in range(len(xy)):
        if suppressed[i]:
            continue
        kept.append(i)
        if max_keep is not None and len(kept) == max_keep:
            break
        suppressed |= distance[i] <= threshold
    return order[torch.as_tensor(kept, dtype=torch.long, device=order.device)]
