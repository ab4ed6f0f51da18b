"""CenterPoint training targets of one sample: Gaussian class heatmaps and regression codes at the peak cells."""
from __future__ import annotations

import torch

from fusion.geometry.grids import CartesianGrid
from fusion.models.heads import box_coding
from fusion.ops.gaussian import draw_gaussian, gaussian_radius


def center_targets(boxes: torch.Tensor, labels: torch.Tensor, task_labels: list[int], grid: CartesianGrid,
                   min_radius: int = 2, min_overlap: float = 0.1, max_objects: int = 500):
    """Targets of the classes ``task_labels`` for boxes ``[M, 9]`` with labels ``[M]``.

    Returns:
        heatmap ``[n_t, ny, nx]``, peak cell index ``[max_objects]`` long (``row*nx + col``), mask ``[max_objects]``
        and codes ``[max_objects, 10]``; boxes whose centre is outside the grid are skipped.
    """
    heatmap = torch.zeros(len(task_labels), grid.ny, grid.nx)
    index = torch.zeros(max_objects, dtype=torch.long)
    mask = torch.zeros(max_objects)
    codes = torch.zeros(max_objects, box_coding.CODE_DIM)
    boxes, labels = boxes.detach().float().cpu(), labels.cpu()
    count = 0
    for box, label in zip(boxes, labels.tolist()):
        if label not in task_labels or count == max_objects:
            continue
        cell = torch.floor(box_coding.continuous_cell(box[None], grid)[0]).long()
        col, row = int(cell[0]), int(cell[1])
        if not (0 <= col < grid.nx and 0 <= row < grid.ny):
            continue
        radius = gaussian_radius(float(box[3]) / grid.dx, float(box[4]) / grid.dy, min_overlap)
        draw_gaussian(heatmap[task_labels.index(label)], (col, row), max(min_radius, int(radius)))
        index[count] = row * grid.nx + col
        mask[count] = 1
        codes[count] = box_coding.encode(box[None], cell[None], grid)[0]
        count += 1
    return heatmap, index, mask, codes
