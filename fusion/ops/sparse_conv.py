"""Sparse 3-D convolution in pure PyTorch: gather - GEMM - scatter over kernel offsets (what spconv does on CPU).

A sparse tensor is ``features [V, C]`` at ``coords [V, 4]`` long ``(batch, z, y, x)`` in a grid of ``shape (nz, ny, nx)``.
Weights are ``[kz, ky, kx, C_in, C_out]``; the convolution is the dense ``out[q] = sum_o in[q*stride - pad + o] W[o]``
evaluated only at the output sites: the input sites for a submanifold convolution, every site reached by an input
for a strided one. The same module also runs on an ``spconv.SparseConvTensor`` (:mod:`fusion.ops.spconv_backend`).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import torch
from torch import nn

from fusion.ops.spconv_backend import spconv_conv3d


@dataclass
class SparseTensor:
    """``rules`` caches the neighbour pairs of convolutions over these sites (shared by tensors with equal coords)."""

    features: torch.Tensor
    coords: torch.Tensor
    shape: tuple[int, int, int]
    batch_size: int
    rules: dict = field(default_factory=dict)

    def keys(self) -> torch.Tensor:
        nz, ny, nx = self.shape
        b, z, y, x = self.coords.unbind(1)
        return ((b * nz + z) * ny + y) * nx + x

    def replace_feature(self, features: torch.Tensor) -> "SparseTensor":
        """The same sites (and rule cache) with new features; spconv's ``SparseConvTensor`` has the same method."""
        return SparseTensor(features, self.coords, self.shape, self.batch_size, self.rules)

    def dense(self) -> torch.Tensor:
        """``[B, C, nz, ny, nx]`` with zeros at inactive sites."""
        return dense(self.features, self.coords, self.shape, self.batch_size)


def dense(features: torch.Tensor, coords: torch.Tensor, shape, batch_size: int) -> torch.Tensor:
    """``[B, C, nz, ny, nx]`` of ``features [V, C]`` at ``coords [V, 4]``, zeros at inactive sites."""
    out = features.new_zeros(batch_size, *shape, features.shape[1])
    b, z, y, x = coords.long().unbind(1)
    out[b, z, y, x] = features
    return out.permute(0, 4, 1, 2, 3)


class SparseConv3d(nn.Module):
    """Sparse convolution; ``submanifold=True`` keeps the input sites (stride 1, centred kernel). Under spconv,
    submanifold convolutions with the same ``indice_key`` share one rulebook (the torch path shares rules by itself)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size=3, stride=1, padding=None,
                 submanifold: bool = False, bias: bool = False, indice_key: str | None = None):
        super().__init__()
        self.kernel_size = _triple(kernel_size)
        self.stride = _triple(stride)
        self.padding = tuple(k // 2 for k in self.kernel_size) if padding is None else _triple(padding)
        self.submanifold = submanifold
        self.indice_key = indice_key
        if submanifold and (self.stride != (1, 1, 1) or any(k % 2 == 0 for k in self.kernel_size)):
            raise ValueError("a submanifold convolution needs stride 1 and an odd kernel")
        self.weight = nn.Parameter(torch.empty(*self.kernel_size, in_channels, out_channels))
        fan_in = in_channels * math.prod(self.kernel_size)
        nn.init.uniform_(self.weight, -1 / math.sqrt(fan_in), 1 / math.sqrt(fan_in))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None

    def output_shape(self, shape: tuple[int, int, int]) -> tuple[int, int, int]:
        if self.submanifold:
            return shape
        return tuple((n + 2 * p - k) // s + 1 for n, p, k, s in zip(shape, self.padding, self.kernel_size, self.stride))

    def forward(self, x):
        """A :class:`SparseTensor` through the torch path, an ``spconv.SparseConvTensor`` through spconv."""
        if not isinstance(x, SparseTensor):
            return spconv_conv3d(self, x)
        key = (self.kernel_size, self.stride, self.padding, self.submanifold)
        if key not in x.rules:
            x.rules[key] = self._rulebook(x)
        out_coords, out_shape, pairs, out_rules = x.rules[key]
        features = x.features.new_zeros(out_coords.shape[0], self.weight.shape[-1])
        for offset, source, target in pairs:
            features.index_add_(0, target, (x.features[source] @ self.weight[offset]).to(features.dtype))
        if self.bias is not None:
            features = features + self.bias
        return SparseTensor(features, out_coords, out_shape, x.batch_size, out_rules)

    def _rulebook(self, x: SparseTensor):
        """Output sites, their shape, ``(offset, input rows, output rows)`` per kernel offset, and the rule cache
        of the output sites."""
        out_shape = self.output_shape(x.shape)
        offsets = list(itertools.product(*(range(k) for k in self.kernel_size)))
        spatial = x.coords[:, 1:]
        pad = spatial.new_tensor(self.padding)
        stride = spatial.new_tensor(self.stride)
        limits = spatial.new_tensor(out_shape)
        nz, ny, nx = out_shape
        targets = []
        for offset in offsets:
            q, ok = _target(spatial, spatial.new_tensor(offset), pad, stride, limits)
            targets.append((((x.coords[:, 0] * nz + q[:, 0]) * ny + q[:, 1]) * nx + q[:, 2], ok))
        if self.submanifold:
            out_coords, out_rules = x.coords, x.rules
            out_keys = x.keys()
        else:
            out_keys = torch.unique(torch.cat([key[ok] for key, ok in targets]))
            out_coords = torch.stack([out_keys // (nz * ny * nx), out_keys // (ny * nx) % nz, out_keys // nx % ny,
                                      out_keys % nx], 1)
            out_rules = {}
        order = torch.argsort(out_keys)
        sorted_keys = out_keys[order]
        pairs = []
        for offset, (key, ok) in zip(offsets, targets):
            if not sorted_keys.numel():
                break
            position = torch.searchsorted(sorted_keys, key).clamp_max(sorted_keys.numel() - 1)
            ok = ok & (sorted_keys[position] == key)
            if ok.any():
                pairs.append((offset, torch.nonzero(ok).squeeze(1), order[position[ok]]))
        return out_coords, out_shape, pairs, out_rules


def _target(spatial, offset, pad, stride, limits):
    """Output site ``q`` with ``q*stride - pad + offset = p`` for input sites ``p``, and whether it exists."""
    shifted = spatial + pad - offset
    q = torch.div(shifted, stride, rounding_mode="floor")
    ok = ((shifted - q * stride) == 0).all(1) & (q >= 0).all(1) & (q < limits).all(1)
    return q, ok


def _triple(value) -> tuple[int, int, int]:
    return tuple(value) if isinstance(value, (tuple, list)) else (value, value, value)
