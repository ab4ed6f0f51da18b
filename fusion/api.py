"""Python API of ``fusion``: what ``fusionkit train`` and ``fusionkit test`` do, returning results instead of
printing them.

    import fusion
    config = fusion.detector_config("ga_hf_c", dataset="kitti360", size="small", depth_loss_weight=1.0)
    run = fusion.train(config, "store/", "runs/ga_hf", max_steps=300, init_from="runs/centerpoint/checkpoint.pt")
    predictions = fusion.predict(run.checkpoint, "store/", "kitti360_val", out="results.json", evaluate=True)
    predictions.metrics["NDS"], predictions.metrics["camera_contribution/NDS"]

Bad input raises :class:`calibkit.cli_support.UserError` with the one-line message the commands print.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

from calibkit.cli_support import UserError, atomic_write_text, check_writable_folder

from fusion.config import ConfigError, DetectorConfig, load_config_file
from fusion.configs import TRAINING, VARIANTS, build_config

CAMERA_FIELDS = ("frustum_z", "depth_loss_weight", "camera_only_loss_weight", "weights")


@dataclass
class TrainResult:
    """A finished (or resumed and finished) run: the trained ``model`` (eval mode), its ``config``, the run folder
    ``out`` with ``checkpoint``, the last ``step`` of ``total_steps``, the per-step ``history`` rows of
    ``losses.csv`` and this process's ``rank`` under ``torchrun`` (0 otherwise; rank 0 writes the run folder)."""

    model: object
    config: DetectorConfig
    out: Path
    step: int
    total_steps: int
    history: list[dict]
    rank: int = 0

    @property
    def checkpoint(self) -> Path:
        from fusion.training.loop import CHECKPOINT

        return self.out / CHECKPOINT


@dataclass
class Predictions:
    """A split's nuScenes ``submission`` (global frame), where it was written (``path``, or None), the camera
    ``diagnostics`` (:mod:`fusion.diagnostics`; None without a camera) and, with ``evaluate=True``, ``metrics``
    (``mAP``, ``NDS``, ``AP <class>``, and for fusion models the camera and LiDAR contributions)."""

    submission: dict
    path: Path | None
    diagnostics: dict | None
    metrics: dict | None


def detector_config(name: str, dataset: str | None = None, size: str | None = None, **camera_fields) -> DetectorConfig:
    """A named config (``dataset`` and ``size`` needed) or a YAML config file, with camera fields of
    ``CAMERA_FIELDS`` replaced (None leaves a field as it is)."""
    if name in VARIANTS:
        if dataset is None or size is None:
            raise UserError(f"--config {name} needs --dataset and --size")
        result = build_config(name, dataset, size)
    elif name.endswith((".yaml", ".yml")) or Path(name).exists():
        if dataset is not None or size is not None:
            raise UserError(f"{name}: --dataset/--size come from the config file, not the command line")
        try:
            result = load_config_file(name)
        except ConfigError as error:
            raise UserError(str(error)) from None
    else:
        raise UserError(f"--config: unknown config {name!r}; choose from {', '.join(VARIANTS)} or a YAML file")
    changes = {key: value for key, value in camera_fields.items() if value is not None}
    unknown = sorted(set(changes) - set(CAMERA_FIELDS))
    if unknown:
        raise UserError(f"{unknown[0]}: not a camera field that can be set here ({', '.join(CAMERA_FIELDS)})")
    if changes:
        if result.camera is None:
            raise UserError(f"--{next(iter(changes)).replace('_', '-')}: config {result.name} has no camera stream")
        if "frustum_z" in changes:
            changes["frustum_z"] = tuple(changes["frustum_z"])
        for key in ("depth_loss_weight", "camera_only_loss_weight"):
            if key in changes and not 0 <= changes[key] < math.inf:
                raise UserError(f"--{key.replace('_', '-')}: expected a finite weight >= 0, got {changes[key]}")
        result = dataclasses.replace(result, camera=dataclasses.replace(result.camera, **changes))
    weights = result.camera.weights if result.camera is not None else None
    if weights is not None and not Path(weights).is_file():
        raise UserError(f"{weights}: image backbone weights file not found (field camera.weights)")
    return result


# option -> (smallest value, whether the smallest is allowed): counts and finite sizes of ``train`` (None = default)
_TRAINING_BOUNDS = {"max_steps": (1, True), "epochs": (1, True), "batch_size": (1, True), "lr": (0.0, False),
                    "weight_decay": (0.0, True), "warmup_steps": (0, True), "grad_clip": (0.0, False),
                    "checkpoint_every": (1, True), "validate_every": (0, True), "precise_bn": (0, True),
                    "image_rotation": (0.0, True), "workers": (0, True)}


def _check_training_options(**options) -> None:
    """UserError naming the first option that is not a finite number within its bound."""
    for name, value in options.items():
        low, inclusive = _TRAINING_BOUNDS[name]
        if value is None:
            continue
        if not math.isfinite(value) or value < low or (value == low and not inclusive):
            bound = f"{'>=' if inclusive else '>'} {low}"
            raise UserError(f"--{name.replace('_', '-')}: expected a finite number {bound}, got {value}")


def train(config: DetectorConfig, data, out, *, split: str | None = None, val_split: str | None = None,
          max_steps: int | None = None, epochs: int = 20, batch_size: int = 2, lr: float | None = None,
          weight_decay: float = 0.01, warmup_steps: int | None = None, grad_clip: float = 35.0,
          checkpoint_every: int = 500, validate_every: int = 0, precise_bn: int | None = None,
          sync_bn: bool = False, augment: bool = True, image_rotation: float | None = None, workers: int = 0,
          seed: int = 0, device: str = "cpu", lr_scale: tuple[tuple[str, float], ...] | None = None,
          init_from: str | None = None, freeze_loaded: bool = False, resume: bool = False,
          progress: bool = True, source: str | None = None) -> TrainResult:
    """Train ``config`` on split ``split`` (default ``<dataset>_train``) of the store ``data`` into the run folder
    ``out``, as ``fusionkit train`` with the same option names (``image_rotation`` in degrees; None = the size's
    recipe). Under ``torchrun`` every process trains a DistributedDataParallel replica. ``source`` (e.g. the config
    file) is named in the error of a config that does not build."""
    import torch

    from fusion.data.dataset import Augmentation
    from fusion.inference import validation_metrics
    from fusion.training.loop import CHECKPOINT, TrainOptions
    from fusion.training.loop import train as run_training

    _check_training_options(max_steps=max_steps, epochs=epochs, batch_size=batch_size, lr=lr,
                            weight_decay=weight_decay, warmup_steps=warmup_steps, grad_clip=grad_clip,
                            checkpoint_every=checkpoint_every, validate_every=validate_every, precise_bn=precise_bn,
                            image_rotation=image_rotation, workers=workers)
    model = build_model(config, source)  # reject a bad config before any data is read
    recipe = TRAINING[config.size]
    lr_scale = checked_lr_scale(lr_scale if lr_scale is not None else recipe.get("lr_scale", ()))
    if init_from is not None:
        read_checkpoint(init_from)  # a missing or unreadable first stage stops the run before any data is read
    if freeze_loaded and init_from is None:
        raise UserError("--freeze-loaded: needs --init-from")
    if device == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA device is available")
    if sync_bn and device != "cuda":
        raise UserError("--sync-bn: torch's SyncBatchNorm runs on CUDA devices only; train on the CPU without it")
    split = split or f"{config.dataset}_train"
    rotation = recipe["image_rotation"] if image_rotation is None else math.radians(image_rotation)
    dataset = store_dataset(data, split, config, Augmentation(image_rotation=rotation) if augment else None)
    validation = None
    validation_split = val_split or f"{config.dataset}_val"
    try:
        validation = store_dataset(data, validation_split, config) if validate_every else None
    except UserError:
        if val_split:
            raise
    processes = int(os.environ.get("WORLD_SIZE", "1"))
    if len(dataset) < batch_size * processes:
        raise UserError(f"--batch-size: split {split!r} has {len(dataset)} frames, fewer than one batch of "
                        f"{batch_size} x {processes} process(es)")
    check_writable_folder(out, "training run (--out)")   # before any step, not at the first checkpoint
    if resume:
        check_resumable(Path(out) / CHECKPOINT, model)
    device = _distributed(device)
    steps = max_steps or epochs * max(1, len(dataset) // (batch_size * processes))
    options = TrainOptions(total_steps=steps, batch_size=batch_size, lr=recipe["lr"] if lr is None else lr,
                           weight_decay=weight_decay,
                           warmup_steps=recipe["warmup_steps"] if warmup_steps is None else warmup_steps,
                           grad_clip=grad_clip, checkpoint_every=checkpoint_every, validate_every=validate_every,
                           seed=seed, workers=workers, device=device,
                           precise_bn_batches=recipe["precise_bn_batches"] if precise_bn is None else precise_bn,
                           sync_bn=sync_bn, lr_scale=lr_scale, init_from=init_from, freeze_loaded=freeze_loaded,
                           progress=progress)

    def validate(network, step):
        if torch.distributed.is_initialized() and torch.distributed.get_rank() != 0:
            return {}
        return validation_metrics(network, validation, data, validation_split, config.dataset, batch_size, device)

    rank = torch.distributed.get_rank() if torch.distributed.is_initialized() else 0
    try:
        result = run_training(config, dataset, out, options, resume=resume,
                              validate=validate if validation is not None else None)
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    return TrainResult(result["model"].eval(), config, Path(out), result["step"], steps, result["history"], rank)


def predict(checkpoint, data, split: str, out=None, *, batch_size: int = 2, device: str = "cpu", workers: int = 0,
            ablate: str | None = None, evaluate: bool = False, progress: bool = True) -> Predictions:
    """The nuScenes submission of ``split`` by a ``fusionkit train`` checkpoint, written to ``out`` when given, as
    ``fusionkit test`` (``ablate``: ``camera`` or ``lidar`` zeroes that stream's BEV; ``evaluate``: also the metrics
    from the eval package and, for a fusion model without ``ablate``, both stream contributions)."""
    import torch

    from fusion.diagnostics import CameraDiagnostics
    from fusion.inference import evaluate_submission, predict_submissions

    _check_training_options(batch_size=batch_size, workers=workers)
    if device == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA device is available")
    model, config = load_trained_model(checkpoint, device)
    if ablate == "camera" and config.camera is None or ablate == "lidar" and config.lidar is None:
        raise UserError(f"--ablate {ablate}: config {config.name} has no {ablate} stream")
    dataset = store_dataset(data, split, config)
    contributions = evaluate and ablate is None and config.camera is not None and config.lidar is not None
    diagnostics = CameraDiagnostics() if model.view_transform is not None else None  # CMT lifts no camera
    submissions = predict_submissions(model, dataset, (None, "camera", "lidar") if contributions else (ablate,),
                                      batch_size, device, workers, progress, diagnostics)
    submission = submissions[ablate]
    if out is not None:
        atomic_write_text(out, json.dumps(submission))
    metrics = None
    if evaluate:
        from eval.api import load_ground_truth, resolve_config

        ground_truth = load_ground_truth(data, resolve_config(config.dataset), split)  # once for all three
        result = evaluate_submission(submission, ground_truth, split, config.dataset)
        metrics = {"mAP": result.mean_ap, "NDS": result.nd_score,
                   **{f"AP {name}": value for name, value in result.mean_dist_aps.items()}}
        if contributions:
            for stream in ("camera", "lidar"):
                ablated = evaluate_submission(submissions[stream], ground_truth, split, config.dataset)
                metrics[f"{stream}_contribution/mAP"] = result.mean_ap - ablated.mean_ap
                metrics[f"{stream}_contribution/NDS"] = result.nd_score - ablated.nd_score
    diagnostics = diagnostics.result() if diagnostics is not None else None
    return Predictions(submission, Path(out) if out is not None else None, diagnostics, metrics)


def build_model(config: DetectorConfig, source: str | None = None):
    """The detector of ``config``; construction errors become one-line user errors naming ``source`` (or the
    image backbone weights file that is not a weights-only state dict: it is refused, never unpickled)."""
    import pickle

    from fusion.models.detector import Detector

    try:
        return Detector(config)
    except (pickle.UnpicklingError, EOFError) as error:
        raise UserError(f"{config.camera.weights}: not a weights-only state dict, refused (field camera.weights: "
                        f"{str(error).splitlines()[0]})") from None
    except (ValueError, RuntimeError) as error:
        raise UserError(f"{source or 'config ' + config.name}: {error}") from None


def checked_lr_scale(pairs) -> tuple[tuple[str, float], ...]:
    from fusion.training.loop import check_lr_scale

    try:
        check_lr_scale(tuple(pairs))
    except ValueError as error:
        raise UserError(f"--{error}") from None
    return tuple(pairs)


def store_dataset(root, split, config, augment=None, tokens=None):
    from fusion.data.dataset import StoreDataset
    from fusion.data.store import StoreError

    try:
        return StoreDataset(root, split, config, augment=augment, tokens=tokens)
    except StoreError as error:
        raise UserError(str(error)) from None


def _distributed(device: str):
    """Join the torchrun process group when there is one; returns the device of this process."""
    import torch

    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return device
    backend = "nccl" if device == "cuda" else "gloo"
    torch.distributed.init_process_group(backend)
    if device == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        return f"cuda:{local}"
    return device


def read_checkpoint(path, device: str = "cpu") -> dict:
    """The state of a ``fusionkit train`` checkpoint (``weights_only=True``); UserError naming ``path`` when it is
    missing, unreadable or lacks its ``config`` and ``model``."""
    from fusion.training.checkpoint import load_checkpoint

    try:
        state = load_checkpoint(path, map_location=device)
    except FileNotFoundError:
        raise UserError(f"{path}: checkpoint not found") from None
    except Exception as error:  # torch reports corrupt or foreign files with several exception types
        raise UserError(f"{path}: not a readable checkpoint ({type(error).__name__})") from None
    if not isinstance(state, dict) or not isinstance(state.get("config"), dict) or \
            not isinstance(state.get("model"), dict):
        raise UserError(f"{path}: not a fusionkit checkpoint (fields 'config' and 'model' missing)")
    return state


def check_resumable(path: Path, model) -> None:
    """``--resume`` from ``path`` (when it exists): it must read and hold ``model``'s tensors with their shapes."""
    if not path.exists():
        return
    stored, own = read_checkpoint(path)["model"], model.state_dict()
    for name, tensor in own.items():
        found = stored.get(name)
        if found is None or tuple(getattr(found, "shape", ())) != tuple(tensor.shape):
            shape = "missing" if found is None else f"shape {tuple(getattr(found, 'shape', ()))}"
            raise UserError(f"{path}: field 'model.{name}': {shape}, this config has {tuple(tensor.shape)} (written "
                            "by another config; use a new --out or the same config)")


def load_trained_model(path, device: str = "cpu"):
    """Detector (eval mode) and config from a ``fusionkit train`` checkpoint (``weights_only=True``)."""
    from fusion.config import config_from_dict

    state = read_checkpoint(path, device)
    try:
        restored = config_from_dict(state["config"])
    except (TypeError, ValueError, AttributeError) as error:
        raise UserError(f"{path}: field 'config': not a detector config ({error})") from None
    if restored.camera is not None and restored.camera.weights is not None:  # the trained weights replace them
        restored = dataclasses.replace(restored, camera=dataclasses.replace(restored.camera, weights=None))
    model = build_model(restored).to(device)
    model.load_state_dict(state["model"])
    return model.eval(), restored
