"""Typed detector configuration (frozen dataclasses) and loading of YAML config files over a named preset."""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fusion.geometry.grids import CartesianGrid, PolarGrid


@dataclass(frozen=True)
class CameraConfig:
    """Camera stream. ``input_size`` is ``(w, h)`` of the network input; ``grid`` is ``polar``, ``cartesian`` or
    ``rays`` (no lifting: image tokens at their rays for the CMT head); ``ray_model`` is ``true`` (the camera's own
    model, range depth) or ``pinhole`` (its pinhole approximation,
    z-depth); ``decode_in_polar`` runs the BEV decoder on the polar grid and warps its output (camera-only).
    ``frustum_z`` is the ``(z0, z1)`` slab (ego frame, metres) of lifted camera points kept by the splat, ``()`` for
    the BEV grid's LiDAR slab (BEVFusion gives its frustum its own, wider range); ``depth_loss_weight`` > 0 adds
    BEVDepth-style supervision of the depth distribution by LiDAR points seen through each pixel's ray (0 = off,
    as in the paper); ``camera_only_loss_weight`` > 0 (fusion models) adds the detection loss of a second pass with
    the LiDAR BEV zeroed, through the same fuser, decoder and head (0 = off, as in the paper); ``backbone`` is the
    image trunk, ``resnet50`` or ``resnet18``."""

    input_size: tuple[int, int]
    num_cameras: int = 2
    backbone_width: int = 64
    fpn_channels: int = 256
    bev_channels: int = 80
    depth_bins: tuple[float, float, float] = (1.0, 52.0, 0.5)
    grid: str = "polar"
    polar_rings: int = 64
    polar_rho_max: float = 51.2
    polar_sectors: int = 256
    ray_model: str = "true"
    decode_in_polar: bool = False
    mean_pool: bool = False
    weights: str | None = None
    frustum_z: tuple[float, ...] = ()
    depth_loss_weight: float = 0.0
    camera_only_loss_weight: float = 0.0
    backbone: str = "resnet50"

    def z_slab(self, bev: "BEVConfig") -> tuple[float, float]:
        """``(z0, z1)`` of the lifted points the splat keeps."""
        if not self.frustum_z:
            return bev.z0, bev.z1
        if len(self.frustum_z) != 2 or not self.frustum_z[0] < self.frustum_z[1]:
            raise ValueError(f"field 'camera.frustum_z': expected [z0, z1] with z0 < z1, got {list(self.frustum_z)}")
        return float(self.frustum_z[0]), float(self.frustum_z[1])

    def polar_grid(self, bev: "BEVConfig") -> PolarGrid:
        return PolarGrid(0.0, self.polar_rho_max, self.polar_rings, self.polar_sectors, *self.z_slab(bev))

    def lift_grid(self, bev: "BEVConfig") -> PolarGrid | CartesianGrid:
        """The grid the camera features are splatted into: polar, or the BEV grid with the frustum's z slab."""
        if self.grid == "polar":
            return self.polar_grid(bev)
        z0, z1 = self.z_slab(bev)
        return dataclasses.replace(bev.grid(), z0=z0, z1=z1)


@dataclass(frozen=True)
class LidarConfig:
    """LiDAR stream: ``pillars`` (pure PyTorch, CPU default), ``sparse_voxel`` (SECOND sparse encoder) or
    ``cylinder`` (Cylinder3D: cylindrical voxels, asymmetric sparse convolutions, ``cylinder_stages``; polar pillars
    when empty) on the ``sparse_backend`` ``auto`` (spconv for CUDA inputs when importable, else pure PyTorch),
    ``spconv`` or ``torch``. A ``cylinder`` stream gives a polar BEV of ``polar_rings`` x ``polar_sectors`` cells out
    to ``polar_rho_max``."""

    encoder: str = "pillars"
    point_features: int = 4
    pillar_channels: tuple[int, ...] = (64,)
    voxel_z: float = 0.2
    stages: tuple[tuple[int, ...], ...] = ((16, 16, 32), (32, 32, 64), (64, 64, 128), (128, 128))
    max_voxels: int | None = None
    sparse_backend: str = "auto"
    point_channels: tuple[int, ...] = (64, 128, 32)
    cylinder_stages: tuple[int, ...] = (64, 128)
    polar_rings: int = 64
    polar_rho_max: float = 51.2
    polar_sectors: int = 256

    def polar_grid(self, bev: "BEVConfig") -> PolarGrid:
        """The polar BEV grid of a ``cylinder`` stream (the LiDAR voxel slab of ``bev``)."""
        return PolarGrid(0.0, self.polar_rho_max, self.polar_rings, self.polar_sectors, bev.z0, bev.z1)


@dataclass(frozen=True)
class BEVConfig:
    """Cartesian BEV grid: square ``[-half_range, half_range)`` in x and y, ``cell`` metres, z slab."""

    half_range: float = 51.2
    cell: float = 0.8
    z0: float = -5.0
    z1: float = 3.0

    def grid(self) -> CartesianGrid:
        r = self.half_range
        return CartesianGrid(-r, r, -r, r, self.cell, self.cell, self.z0, self.z1)


@dataclass(frozen=True)
class DecoderConfig:
    channels: tuple[int, ...] = (128, 256)
    layers: tuple[int, ...] = (5, 5)
    strides: tuple[int, ...] = (1, 2)
    fpn_channels: tuple[int, ...] = (256, 256)
    upsample: tuple[int, ...] = (1, 2)


@dataclass(frozen=True)
class HeadConfig:
    """``center`` (CenterPoint), ``transfusion``, ``dal`` (CenterPoint with DAL's split) or ``cmt`` (CMT's query
    decoder, ``decoder_layers`` layers); ``tasks`` groups class names (CenterPoint and DAL)."""

    kind: str = "center"
    tasks: tuple[tuple[str, ...], ...] = ()
    nms_radius: tuple[float, ...] = ()
    shared_channels: int = 64
    num_proposals: int = 200
    hidden: int = 128
    attention_heads: int = 8
    ffn: int = 256
    score_threshold: float = 0.1
    decoder_layers: int = 6


@dataclass(frozen=True)
class DetectorConfig:
    name: str
    dataset: str
    size: str
    class_names: tuple[str, ...]
    with_velocity: bool
    bev: BEVConfig
    head: HeadConfig
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    camera: CameraConfig | None = None
    lidar: LidarConfig | None = None
    fusion: str | None = None
    fused_channels: int = 256

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class ConfigError(ValueError):
    """A config file or field is wrong; the message names both."""


def apply_overrides(config, overrides: dict, source: str, prefix: str = ""):
    """``config`` with the fields in ``overrides`` (nested dicts for nested configs) replaced, types checked."""
    if not isinstance(overrides, dict):
        raise ConfigError(f"{source}: field {prefix or 'top level'} must be a mapping")
    hints = typing.get_type_hints(type(config))
    changes = {}
    for key, value in overrides.items():
        name = f"{prefix}{key}"
        if key not in hints:
            raise ConfigError(f"{source}: unknown field {name!r}")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current):
            changes[key] = apply_overrides(current, value, source, name + ".")
        elif value is None or current is None and isinstance(value, dict):
            raise ConfigError(f"{source}: field {name!r} cannot be set this way")
        else:
            changes[key] = _coerce(value, current, f"{source}: field {name!r}")
    return dataclasses.replace(config, **changes)


def _flat(values):
    """The leaves of nested lists or tuples."""
    for value in values:
        if isinstance(value, (list, tuple)):
            yield from _flat(value)
        else:
            yield value


def _coerce(value, current, where: str):
    if isinstance(current, bool) or isinstance(value, bool):
        if not isinstance(value, bool) or not isinstance(current, (bool, type(None))):
            raise ConfigError(f"{where} must be {type(current).__name__}, got {value!r}")
        return value
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        integers = all(isinstance(v, int) for v in _flat(current)) and any(True for _ in _flat(current))
        for item in _flat(value):
            if isinstance(item, bool) or not isinstance(item, (int, float, str)) or \
                    isinstance(item, float) and not math.isfinite(item):
                raise ConfigError(f"{where}: expected finite numbers, got {item!r}")
            if integers and not (isinstance(item, int) or isinstance(item, float) and item.is_integer()):
                raise ConfigError(f"{where}: expected integers, got {item!r}")
        return tuple(tuple(v) if isinstance(v, list) else v for v in value)
    if isinstance(current, (int, float)) and not isinstance(value, (int, float)):
        raise ConfigError(f"{where} must be a number, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    if isinstance(current, int) and not isinstance(current, bool) and isinstance(value, float):
        if not value.is_integer():
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return int(value)
    if isinstance(current, str) and not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return type(current)(value) if current is not None else value


def load_config_file(path: str | Path) -> DetectorConfig:
    """Read a YAML file ``{config: NAME, dataset: D, size: S, <field>: <override>...}``."""
    from calibkit.io.opencv_yaml import load_yaml
    from fusion.configs import build_config

    path = Path(path)
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ConfigError(f"{path}: cannot read ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise ConfigError(f"{path}: not UTF-8 text (byte {error.start})") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    missing = [key for key in ("config", "dataset", "size") if key not in data]
    if missing:
        raise ConfigError(f"{path}: missing field {missing[0]!r}")
    try:
        base = build_config(data.pop("config"), data.pop("dataset"), data.pop("size"))
    except ValueError as error:
        raise ConfigError(f"{path}: {error}") from None
    config = apply_overrides(base, data, str(path))
    for name in ("depth_loss_weight", "camera_only_loss_weight"):
        if config.camera is not None and getattr(config.camera, name) < 0:
            raise ConfigError(f"{path}: field 'camera.{name}' must be >= 0, got {getattr(config.camera, name)}")
    return config


def config_from_dict(data: dict) -> DetectorConfig:
    """Inverse of :meth:`DetectorConfig.to_dict` (as stored in checkpoints)."""
    nested = {"bev": BEVConfig, "head": HeadConfig, "decoder": DecoderConfig, "camera": CameraConfig,
              "lidar": LidarConfig}
    values = {}
    for key, value in data.items():
        if key in nested and value is not None:
            value = nested[key](**{k: _tuples(v) for k, v in value.items()})
        values[key] = _tuples(value)
    return DetectorConfig(**values)


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, (list, tuple)) else value
