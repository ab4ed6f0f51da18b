"""Python API of ``converters``: what the ``convertkit`` commands do, returning results instead of printing them.

    import converters
    replica = converters.synthesize("kitti360", "replica/", frames=40, seed=0, scale=0.5)
    result = converters.convert("kitti360", replica, "store/", images="crop 352x128")
    result.store, result.version, result.report["samples"]
    converters.validate_store("store/")                # [] when the store is valid
    converters.write_infos("store/", "mmdet3d")         # {split: info file}

Bad input raises :class:`calibkit.cli_support.UserError` with the one-line message the commands print.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

from calibkit.cli_support import UserError

# dataset -> (module with DATASET, plan_scenes, convert_frames and optionally prepare; default version)
CONVERTERS = {"kitti360": ("converters.kitti360", "v1.0-kitti360"),
              "fisheye3dod": ("converters.fisheye3dod", "v1.0-fisheye3dod"),
              "dur360bev": ("converters.dur360bev", "v1.0-dur360bev")}
WITH_CALIBRATION = ("dur360bev",)


@dataclass(frozen=True)
class ConversionResult:
    """A conversion: the ``store`` root, its ``version`` folder name and the ``report`` of
    ``conversion_report.json`` (None while other shards of the plan remain)."""

    store: Path
    version: str
    report: dict | None


def synthesize(dataset: str, out, *, frames: int, seed: int, scale: float = 1.0, motion_distortion: bool = False,
               progress: bool = True) -> Path:
    """Write a synthetic replica of ``dataset`` in its native layout into ``out`` (``convertkit synth``)."""
    from converters.synth.cli import MAX_FRAMES, WRITERS
    from converters.synth.output import staging_folder

    if dataset not in WRITERS:
        raise UserError(f"dataset: expected one of {', '.join(WRITERS)}, got {dataset!r}")
    if not 1 <= frames <= MAX_FRAMES:
        raise UserError(f"--frames: expected 1..{MAX_FRAMES}, got {frames}")
    if not 0.05 <= scale <= 1.0:
        raise UserError(f"--scale: expected a factor in [0.05, 1], got {scale}")
    if seed < 0:
        raise UserError(f"--seed: expected a non-negative integer, got {seed}")
    if motion_distortion and dataset != "kitti360":
        raise UserError("--motion-distortion: only for kitti360")
    options = {"motion_distortion": True} if motion_distortion else {}
    writer = importlib.import_module(WRITERS[dataset])
    with staging_folder(Path(out)) as root:
        writer.write(root, frames, seed, scale, progress=progress, **options)
    return Path(out)


def convert(dataset: str, source, out, *, version: str | None = None, subsample: int = 1, images: str = "link",
            workers: int = 1, shard: str = "0/1", resume: bool = False, skip_bad: bool = False,
            follow_symlinks: bool = False, calibration=None, progress: bool = True) -> ConversionResult:
    """Convert the dataset at ``source`` into a nuScenes store at ``out`` (``convertkit DATASET``); ``images`` is
    ``link``, ``copy`` or ``crop WxH``; ``calibration`` only for Dur360BEV."""
    from converters.image_crop import parse_size
    from converters.pipeline import RunOptions, convert as run_conversion, parse_shard
    from converters.work import IMAGE_MODES, Options

    if dataset not in CONVERTERS:
        raise UserError(f"dataset: expected one of {', '.join(CONVERTERS)}, got {dataset!r}")
    module_name, default_version = CONVERTERS[dataset]
    version = default_version if version is None else version
    if subsample < 1:
        raise UserError(f"--subsample: expected a positive integer, got {subsample}")
    if workers < 1:
        raise UserError(f"--workers: expected a positive integer, got {workers}")
    if not version or "/" in version or version.startswith("."):
        raise UserError(f"--version: expected a folder name, got {version!r}")
    if calibration is not None and dataset not in WITH_CALIBRATION:
        raise UserError(f"--calibration: only for {', '.join(WITH_CALIBRATION)}")
    calibration = Path(calibration) if calibration is not None else None
    if calibration is not None and not calibration.is_file():
        raise UserError(f"--calibration: {calibration}: no such file")
    mode, *size = images.split()
    if mode not in IMAGE_MODES or len(size) != (mode == "crop"):
        raise UserError(f"--images: expected link, copy or crop WxH, got {images!r}")
    options = Options(images=mode, crop=parse_size(size[0]) if size else None, skip_bad=skip_bad,
                      calibration=calibration.resolve() if calibration else None, follow_symlinks=follow_symlinks)
    module = importlib.import_module(module_name)
    report = run_conversion(module, Path(source), Path(out),
                            RunOptions(version, subsample, workers, parse_shard(shard), resume, progress), options)
    return ConversionResult(Path(out), version, report)


def validate_store(store, version: str | None = None) -> list[str]:
    """The problems ``convertkit check`` finds in a store (empty when it is valid)."""
    from converters.check import check_store

    return check_store(Path(store), version)[0]


def write_infos(store, format: str = "mmdet3d", *, sweeps: int = 10, version: str | None = None,
                out=None) -> dict[str, Path]:
    """MMDetection3D info files of a checked store (``convertkit infos``): ``{split: path}``."""
    from converters.infos import write_infos as write

    return {split: path for split, (path, _) in write(Path(store), format, sweeps, version,
                                                     Path(out) if out is not None else None).items()}
