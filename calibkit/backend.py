"""Array-library dispatch so that camera geometry runs unchanged on numpy arrays and torch tensors.

Geometry functions call ``ops = array_ops(x)`` once and use only the operations below; torch inputs keep their
dtype, device and autograd graph, numpy inputs are computed in float64 unless they are float32.
"""
from __future__ import annotations

import numpy as np


def is_torch(x) -> bool:
    """True for a torch tensor (checked without importing torch)."""
    return type(x).__module__.startswith("torch")


class _NumpyOps:
    name = "numpy"

    @staticmethod
    def asarray(x, like=None):
        dtype = like.dtype if like is not None and np.issubdtype(like.dtype, np.floating) else None
        array = np.asarray(x, dtype=dtype)
        if dtype is None and not np.issubdtype(array.dtype, np.floating):
            array = array.astype(np.float64)
        return array

    sqrt = staticmethod(np.sqrt)
    atan2 = staticmethod(np.arctan2)
    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)
    abs = staticmethod(np.abs)
    where = staticmethod(np.where)
    isfinite = staticmethod(np.isfinite)
    zeros_like = staticmethod(np.zeros_like)
    ones_like = staticmethod(np.ones_like)
    logical_and = staticmethod(np.logical_and)

    @staticmethod
    def stack(arrays, axis=-1):
        return np.stack(arrays, axis=axis)

    @staticmethod
    def clip(x, low=None, high=None):
        return np.clip(x, low, high)

    @staticmethod
    def full_like(x, value, dtype=None):
        return np.full_like(x, value, dtype=dtype)

    @staticmethod
    def detach(x):
        return x

    @staticmethod
    def to_numpy(x):
        return np.asarray(x)

    @staticmethod
    def mask_from_numpy(mask, like):
        return mask

    @staticmethod
    def eps(x) -> float:
        return float(np.finfo(x.dtype).eps) if np.issubdtype(x.dtype, np.floating) else float(np.finfo(float).eps)

    @staticmethod
    def any(x):
        return bool(np.any(x))


class _TorchOps:
    name = "torch"

    def __init__(self):
        import torch

        self.torch = torch

    def asarray(self, x, like=None):
        torch = self.torch
        if like is not None:
            return torch.as_tensor(x, dtype=like.dtype, device=like.device)
        tensor = torch.as_tensor(x)
        return tensor if tensor.is_floating_point() else tensor.to(torch.get_default_dtype())

    def sqrt(self, x):
        return self.torch.sqrt(x)

    def atan2(self, y, x):
        return self.torch.atan2(y, x)

    def cos(self, x):
        return self.torch.cos(x)

    def sin(self, x):
        return self.torch.sin(x)

    def abs(self, x):
        return self.torch.abs(x)

    def where(self, condition, a, b):
        torch = self.torch
        reference = a if torch.is_tensor(a) else b
        return torch.where(condition, torch.as_tensor(a, dtype=reference.dtype, device=reference.device),
                           torch.as_tensor(b, dtype=reference.dtype, device=reference.device))

    def isfinite(self, x):
        return self.torch.isfinite(x)

    def zeros_like(self, x):
        return self.torch.zeros_like(x)

    def ones_like(self, x):
        return self.torch.ones_like(x)

    def logical_and(self, a, b):
        return self.torch.logical_and(a, b)

    def stack(self, arrays, axis=-1):
        return self.torch.stack(arrays, dim=axis)

    def clip(self, x, low=None, high=None):
        return self.torch.clamp(x, low, high)

    def full_like(self, x, value, dtype=None):
        return self.torch.full_like(x, value, dtype=dtype)

    def detach(self, x):
        return x.detach()

    def to_numpy(self, x):
        return x.detach().cpu().numpy()

    def mask_from_numpy(self, mask, like):
        return self.torch.from_numpy(np.ascontiguousarray(mask)).to(like.device)

    def eps(self, x) -> float:
        return float(self.torch.finfo(x.dtype).eps)

    def any(self, x):
        return bool(self.torch.any(x))


_NUMPY = _NumpyOps()
_TORCH = None


def array_ops(x):
    """The operation set matching ``x`` (numpy for arrays and sequences, torch for tensors)."""
    global _TORCH
    if is_torch(x):
        if _TORCH is None:
            _TORCH = _TorchOps()
        return _TORCH
    return _NUMPY
