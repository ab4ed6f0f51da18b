"""spconv backend of :class:`fusion.ops.sparse_conv.SparseConv3d` and the choice between it and the pure-PyTorch one.

The module's parameter keeps this package's layout ``[kz, ky, kx, C_in, C_out]`` under both backends, so a state
dict (and the optimizer state) moves between them unchanged; :func:`to_spconv_weight` reorders it for spconv at each
call. ``auto`` takes spconv for CUDA inputs only: spconv 2.3.8's CPU kernels race when torch runs more than one thread
(measured: wrong sums at some output sites), so on the CPU ``auto`` is the torch path and an explicit ``spconv``
needs ``torch.set_num_threads(1)``.
"""
from __future__ import annotations

import functools
import importlib
import logging

import torch

BACKENDS = ("auto", "spconv", "torch")
log = logging.getLogger(__name__)


@functools.cache
def spconv_available() -> bool:
    try:
        importlib.import_module("spconv.pytorch")
    except ImportError:
        return False
    return True


def check_backend(name: str) -> None:
    """Raise a one-line ``ValueError`` for an unknown backend or an spconv that cannot be imported."""
    if name not in BACKENDS:
        raise ValueError(f"field 'lidar.sparse_backend': unknown sparse backend {name!r} ({', '.join(BACKENDS)})")
    if name == "spconv" and not spconv_available():
        raise ValueError("field 'lidar.sparse_backend': spconv is requested but not importable "
                         "(install spconv, e.g. spconv-cu120, or use auto/torch)")


def select_backend(name: str, device: torch.device) -> str:
    """``spconv`` or ``torch`` for a (checked) backend name and the device of the inputs; logged once per choice."""
    chosen = "spconv" if name == "spconv" or (name == "auto" and device.type == "cuda" and spconv_available()) \
        else "torch"
    _log_choice(name, device.type, chosen)
    return chosen


@functools.cache
def _log_choice(name: str, device_type: str, chosen: str) -> None:
    log.info("sparse backend %s on %s: %s", name, device_type, chosen)


def to_spconv_weight(weight: torch.Tensor) -> torch.Tensor:
    """``[kz, ky, kx, C_in, C_out]`` (this package) -> spconv 2.x's KRSC ``[C_out, kz, ky, kx, C_in]``."""
    return weight.permute(4, 0, 1, 2, 3).contiguous()


def to_spconv_tensor(features: torch.Tensor, coords: torch.Tensor, shape: tuple[int, int, int], batch_size: int):
    """An ``spconv.SparseConvTensor`` of ``features [V, C]`` at ``coords [V, 4]`` ``(batch, z, y, x)``."""
    import spconv.pytorch as spconv

    return spconv.SparseConvTensor(features, coords.int(), list(shape), batch_size)


def spconv_conv3d(conv, x):
    """``conv`` (a :class:`~fusion.ops.sparse_conv.SparseConv3d`) applied to an ``spconv.SparseConvTensor``."""
    if not x.features.is_cuda:
        if torch.get_num_threads() > 1:
            raise RuntimeError("sparse backend spconv on the CPU needs torch.set_num_threads(1) (its CPU kernels "
                               "race with more threads); use lidar.sparse_backend auto or torch on the CPU")
        _allow_cpu_backward_without_cuda()
    op = _operator(conv.weight.shape[3], conv.weight.shape[4], conv.kernel_size, conv.stride, conv.padding,
                   conv.submanifold, conv.indice_key)
    # the autograd path whenever gradients are recorded (spconv's eval-mode GPU path has none)
    return op._conv_forward(torch.is_grad_enabled(), x, to_spconv_weight(conv.weight), conv.bias)


@functools.cache
def _operator(in_channels, out_channels, kernel_size, stride, padding, submanifold, indice_key):
    """spconv's parameter-free convolution (``SparseConvolutionBase``) for these settings."""
    from spconv.pytorch.conv import SparseConvolutionBase

    op = SparseConvolutionBase(3, in_channels, out_channels, kernel_size, stride, padding, bias=False,
                               subm=submanifold, indice_key=indice_key if submanifold else None)
    if list(op.weight_shape) != [out_channels, *kernel_size, in_channels]:
        raise RuntimeError(f"spconv expects weights of shape {op.weight_shape}, not KRSC; to_spconv_weight needs "
                           "updating for this spconv version")
    return op


@functools.cache
def _allow_cpu_backward_without_cuda() -> None:
    """spconv 2.3.8's CPU backward (``ops.indice_conv_backward``) asks for the current CUDA stream, which raises on a
    machine without a CUDA driver, and then never uses it; its forward passes stream 0 for CPU tensors. Do the same
    there, only where CUDA is unavailable."""
    if not torch.cuda.is_available():
        from spconv.pytorch import ops

        ops.get_current_stream = lambda: 0
