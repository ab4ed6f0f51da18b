"""Forward-difference Jacobian of a bundle-adjustment residual, built sparse from its per-view pose blocks.

The residual of view ``v`` (a contiguous block of rows) depends on the shared parameters and on view ``v``'s own
pose block only, so one evaluation perturbs the same pose entry of every view at once: ``shared + block``
evaluations per Jacobian instead of ``shared + block * views``, and a sparse matrix whose size grows linearly
with the number of views.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

STEP = np.sqrt(np.finfo(float).eps)


def block_jacobian(fun, x: np.ndarray, shared: int, block: int) -> csr_matrix:
    """Jacobian of ``fun`` at ``x`` as a CSR matrix: ``x = [shared..., view 0 block, view 1 block, ...]`` with the
    rows of ``fun`` grouped by view in the same order (equal counts per view)."""
    f0 = fun(x)
    views = (x.size - shared) // block
    rows = f0.size // views
    steps = STEP * np.maximum(1.0, np.abs(x))
    values = np.empty((f0.size, shared + block))  # each row: its shared columns, then its own view's block
    for column in range(shared):
        shifted = x.copy()
        shifted[column] += steps[column]
        values[:, column] = (fun(shifted) - f0) / (shifted[column] - x[column])
    for entry in range(block):
        columns = shared + entry + block * np.arange(views)
        shifted = x.copy()
        shifted[columns] += steps[columns]
        delta = np.repeat(shifted[columns] - x[columns], rows)
        values[:, shared + entry] = (fun(shifted) - f0) / delta
    view_of_row = np.arange(f0.size) // rows
    indices = np.concatenate([np.tile(np.arange(shared), (f0.size, 1)),
                              shared + block * view_of_row[:, None] + np.arange(block)], axis=1)
    pointers = np.arange(f0.size + 1) * (shared + block)
    return csr_matrix((values.ravel(), indices.ravel(), pointers), shape=(f0.size, x.size))
