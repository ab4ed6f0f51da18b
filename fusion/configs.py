"""Named detector configs: the variants of the paper's tables x datasets x sizes.

``build_config(name, dataset, size)``; ``size`` is ``tiny`` (unit tests), ``small`` (CPU demo) or ``full`` (paper
scale: ResNet-50, SECOND sparse voxel encoder, SECOND + FPN [256, 256], paper crops, CenterPoint's nuScenes-style
task groups). The CPU sizes group the classes into two CenterPoint tasks (large / small objects): the per-task
sub-heads are full-resolution 3x3 convolutions and dominated the step time with six tasks. ``TRAINING`` holds each
size's optimiser recipe (the ``fusionkit train`` defaults).
"""
from __future__ import annotations

import math

from calibkit.datasets import CLASSES
from fusion.config import BEVConfig, CameraConfig, DecoderConfig, DetectorConfig, HeadConfig, LidarConfig

DATASETS = {
    "kitti360": {
        "classes": CLASSES["kitti360"],
        "tasks": (("car",), ("truck", "trailer"), ("bus",), ("bicycle", "motorcycle"), ("pedestrian",),
                  ("pole", "object", "traffic_sign")),
        "nms_radius": (4.0, 12.0, 10.0, 0.85, 0.175, 0.175),
        "cpu_tasks": (("car", "truck", "trailer", "bus"),
                      ("bicycle", "motorcycle", "pedestrian", "pole", "object", "traffic_sign")),
        "cpu_nms_radius": (4.0, 0.175),
        "velocity": True, "crop": (704, 256), "half_range": 51.2, "cell": 0.8, "depth": (1.0, 52.0, 0.5),
    },
    "dur360bev": {
        "classes": CLASSES["dur360bev"],
        "tasks": (("car",), ("cyclist", "pedestrian")),
        "nms_radius": (4.0, 0.85),
        "cpu_tasks": (("car",), ("cyclist", "pedestrian")),
        "cpu_nms_radius": (4.0, 0.85),
        "velocity": False, "crop": (640, 320), "half_range": 51.2, "cell": 0.8, "depth": (1.0, 52.0, 0.5),
    },
    "fisheye3dod": {
        "classes": CLASSES["fisheye3dod"],
        "tasks": (("Car", "Van"), ("Truck", "Bus"), ("Pedestrian", "Cyclist")),
        "nms_radius": (4.0, 12.0, 0.85),
        "cpu_tasks": (("Car", "Van", "Truck", "Bus"), ("Pedestrian", "Cyclist")),
        "cpu_nms_radius": (4.0, 0.85),
        "velocity": False, "crop": (800, 384), "half_range": 48.0, "cell": 0.75, "depth": (0.5, 48.5, 0.5),
    },
}

SIZES = {
    # scale: image side relative to full; range_scale / cell_scale: BEV range divided by / cell multiplied by that
    # factor (small keeps the full 51.2 m range on 1.6 m cells: the replica's cars lie 5-50 m out); the rest are
    # absolute widths. "fused" equals the LiDAR BEV's channels (as at full size, 256), so a fusion model started from
    # a LiDAR-only checkpoint (the two-stage recipe) loads its whole decoder and head
    "tiny": {"scale": 4, "range_scale": 4, "cell_scale": 1, "width": 8, "fpn": 32, "cam_bev": 16, "depth_step": 1.5,
             "sectors": 32, "pillars": (16,), "fused": 16,
             "decoder": DecoderConfig((16, 32), (1, 1), (1, 2), (32, 32), (1, 2)), "shared": 16,
             "proposals": 50, "hidden": 32, "heads": 4, "ffn": 64, "query_layers": 1},
    "small": {"scale": 2, "range_scale": 1, "cell_scale": 2, "width": 16, "fpn": 64, "cam_bev": 32, "depth_step": 2.0,
              "sectors": 64, "pillars": (32,), "fused": 32,
              "decoder": DecoderConfig((32, 64), (2, 2), (1, 2), (64, 64), (1, 2)), "shared": 32,
              "proposals": 100, "hidden": 64, "heads": 4, "ffn": 128, "query_layers": 2},
    "full": {"scale": 1, "range_scale": 1, "cell_scale": 1, "width": 64, "fpn": 256, "cam_bev": 80, "depth_step": None,
             "sectors": 256, "pillars": None, "fused": 256, "decoder": DecoderConfig(),
             "shared": 64, "proposals": 200, "hidden": 128, "heads": 8, "ffn": 256, "query_layers": 6},
}

# name: (camera grid, ray model, LiDAR, fusion, head, decode in polar)
VARIANTS = {
    "ga_hf_c": ("polar", "true", True, "da_wcm", "center", False),
    "ga_hf_t": ("polar", "true", True, "da_wcm", "transfusion", False),
    "bevdet": ("cartesian", "pinhole", False, None, "center", False),
    "da_bevdet": ("cartesian", "true", False, None, "center", False),
    "dap_bevdet": ("polar", "true", False, None, "center", True),
    "centerpoint": (None, None, True, None, "center", False),
    "transfusion_l": (None, None, True, None, "transfusion", False),
    "bevfusion": ("cartesian", "true", True, "concat", "center", False),
    "ga_hf_concat": ("polar", "true", True, "concat", "center", False),
    "ga_hf_se": ("polar", "true", True, "se", "center", False),
    "ga_hf_gated": ("polar", "true", True, "gated", "center", False),
    "ga_hf_crossattn": ("polar", "true", True, "cross_attention", "center", False),
    "cylinder3d": (None, None, True, None, "center", False),
    "polar_bevfusion": ("polar", "true", True, "concat", "center", True),
    "dal": ("cartesian", "true", True, "concat", "dal", False),
    "dap_bevdet_large": ("polar", "true", False, None, "center", True),
    "fisheye_bevdet": ("cartesian", "true", False, None, "transfusion", False),
    "dap_bevdet_r18": ("polar", "true", False, None, "center", True),
    "cmt_l": (None, None, True, None, "cmt", False),
    "cmt": ("rays", "true", True, None, "cmt", False),
}
# what the rows above leave at the defaults (docs/model.md §2): the LiDAR encoder (``cylinder``: Cylinder3D's
# asymmetric sparse encoder at every size; ``polar``: polar pillars at the CPU sizes, Cylinder3D's encoder at full),
# the image backbone, the number of cameras, an input larger than the crop and mean pooling in the splat
EXTRAS = {
    "cylinder3d": {"lidar": "cylinder"},
    "polar_bevfusion": {"lidar": "polar"},
    "dap_bevdet_large": {"image_scale": 2},
    "fisheye_bevdet": {"backbone": "resnet18", "cameras": 4, "mean_pool": True},
    "dap_bevdet_r18": {"backbone": "resnet18", "cameras": 4},
}
# Cylinder3D's encoder per size: point-MLP widths, down-sampling stages, voxel height (z layers / 4 remain)
CYLINDER = {"tiny": {"point_channels": (16, 8), "cylinder_stages": (8, 16), "voxel_z": 2.0},
            "small": {"point_channels": (32, 16), "cylinder_stages": (16, 32), "voxel_z": 1.0},
            "full": {"point_channels": (64, 128, 32), "cylinder_stages": (64, 128), "voxel_z": 0.5}}


# training recipe per size: the paper's lr 1e-4 with a 500-step warm-up suits its 20-epoch runs; the CPU sizes train
# for a few hundred steps at most and need a larger rate, a short warm-up and a precise-BN pass at the end (the
# pillar encoder's BN momentum 0.01 leaves the running statistics far from the data after ~100 steps).
# image_rotation: largest in-plane image turn (radians). At paper scale BEVFusion's / BEVDet's +-5.4 deg (docs/model.md
# §9.2: the MMDetection3D image pipeline the paper trains with); the CPU sizes' recipe (§9.3) has no image turn
TRAINING = {"tiny": {"lr": 1e-3, "warmup_steps": 10, "precise_bn_batches": 4, "image_rotation": 0.0},
            "small": {"lr": 2e-3, "warmup_steps": 20, "precise_bn_batches": 10, "image_rotation": 0.0},
            "full": {"lr": 1e-4, "warmup_steps": 500, "precise_bn_batches": 0, "image_rotation": math.radians(5.4)}}


def _input_size(crop: tuple[int, int], scale: float) -> tuple[int, int]:
    """Crop scaled down by ``scale``, rounded down to the feature stride 16."""
    return tuple(max(16, int(side / scale) // 16 * 16) for side in crop)


def _lidar(kind: str | None, size: str, preset: dict, rings: int, rho_max: float, sectors: int) -> LidarConfig:
    """The LiDAR stream: pillars (CPU sizes) or SECOND (full), or a cylindrical partition on the polar grid."""
    if kind is None:
        return LidarConfig("sparse_voxel") if size == "full" else LidarConfig("pillars",
                                                                             pillar_channels=preset["pillars"])
    polar = {"polar_rings": rings, "polar_rho_max": rho_max, "polar_sectors": sectors}
    if kind == "polar" and size != "full":
        return LidarConfig("cylinder", point_channels=preset["pillars"], cylinder_stages=(), **polar)
    return LidarConfig("cylinder", **CYLINDER[size], **polar)


def build_config(name: str, dataset: str, size: str) -> DetectorConfig:
    """The named detector for ``dataset`` at ``size``."""
    if name not in VARIANTS:
        raise ValueError(f"unknown config {name!r}; choose from {', '.join(VARIANTS)}")
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; choose from {', '.join(DATASETS)}")
    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}; choose from {', '.join(SIZES)}")
    grid_kind, ray_model, with_lidar, fusion, head_kind, decode_in_polar = VARIANTS[name]
    extras = EXTRAS.get(name, {})
    data, preset = DATASETS[dataset], SIZES[size]
    bev = BEVConfig(data["half_range"] / preset["range_scale"], data["cell"] * preset["cell_scale"])
    rings, rho_max = 64, 64 * data["cell"]
    if size != "full":  # rings that reach the grid corners, an even number for the stride-2 polar decoder
        rings = 2 * math.ceil(bev.half_range * math.sqrt(2) / bev.cell / 2)
        rho_max = rings * bev.cell

    camera = None
    if grid_kind is not None:
        start, stop, step = data["depth"]
        if preset["depth_step"] is not None:
            step = preset["depth_step"]
            stop = start + step * math.ceil(bev.half_range * math.sqrt(2) / step)
        camera = CameraConfig(_input_size(data["crop"], preset["scale"] / extras.get("image_scale", 1)),
                              extras.get("cameras", 2), preset["width"], preset["fpn"], preset["cam_bev"],
                              (start, stop, step), grid_kind, rings, rho_max, preset["sectors"], ray_model,
                              decode_in_polar, extras.get("mean_pool", False),
                              backbone=extras.get("backbone", "resnet50"))
    lidar = None
    if with_lidar:
        lidar = _lidar(extras.get("lidar"), size, preset, rings, rho_max, preset["sectors"])
    tasks, radii = (data["tasks"], data["nms_radius"]) if size == "full" else (data["cpu_tasks"], data["cpu_nms_radius"])
    head = HeadConfig(head_kind, tasks, radii, preset["shared"], preset["proposals"],
                      preset["hidden"], preset["heads"], preset["ffn"],
                      0.0 if head_kind in ("transfusion", "cmt") else 0.1, preset["query_layers"])
    return DetectorConfig(name, dataset, size, data["classes"], data["velocity"], bev, head, preset["decoder"],
                          camera, lidar, fusion, preset["fused"])

