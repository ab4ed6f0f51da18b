"""``fusionkit``: command-line entry of the fusion package.

* ``fusionkit params --config NAME --dataset D --size S`` (or ``--config FILE.yaml``): parameter count per part and,
  as the last line, ``parameters: N``.
* ``fusionkit train --config ... --data STORE --out RUN [--resume] [--max-steps N] [--device cpu|cuda]``: training
  with checkpoints, loss curves (CSV, PNG) and periodic validation through the eval package; under ``torchrun``
  every process trains a DistributedDataParallel replica.
* ``fusionkit test --checkpoint CKPT --data STORE --split S --out results.json``: the nuScenes submission (global
  frame) of a split.
* ``fusionkit attention --checkpoint CKPT --data STORE --samples 50 --out PNG``: DA-WCM's spatial map averaged over
  samples (the paper's Fig. 4).
* ``fusionkit show --checkpoint CKPT --data STORE --sample TOKEN --out PNG``: fisheye views with projected boxes
  beside the BEV (Fig. 5).
"""
from __future__ import annotations

import json
import math
import os
import pickle
from pathlib import Path

from calibkit.cli_support import ArgumentParser, UserError, atomic_write_text, check_writable_folder, run_cli

from fusion.config import ConfigError, DetectorConfig, load_config_file
from fusion.configs import DATASETS, SIZES, TRAINING, VARIANTS, build_config


def main(argv=None) -> int:
    return run_cli("fusionkit", _main, argv)


def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="fusionkit", description="GA-HF fusion detector and its baselines")
    commands = parser.add_subparsers(dest="command", required=True)
    params = commands.add_parser("params", help="print the parameter count of a config")
    _add_config_arguments(params)

    train = commands.add_parser("train", help="train a config on a store")
    _add_config_arguments(train)
    train.add_argument("--data", required=True, help="nuScenes-format store (dataroot)")
    train.add_argument("--out", required=True, help="run folder (checkpoint.pt, losses.csv, losses.png)")
    train.add_argument("--split", help="training split in splits.json (default DATASET_train)")
    train.add_argument("--val-split", help="validation split (default DATASET_val when it exists)")
    train.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    train.add_argument("--max-steps", type=int, help="schedule length in steps (default: --epochs over the split)")
    train.add_argument("--epochs", type=int, default=20)
    train.add_argument("--batch-size", type=int, default=2)
    train.add_argument("--lr", type=float, help="peak learning rate (default: the size's recipe, 1e-4 for full)")
    train.add_argument("--weight-decay", type=float, default=0.01)
    train.add_argument("--warmup-steps", type=int, help="linear warm-up steps (default: the size's recipe)")
    train.add_argument("--grad-clip", type=float, default=35.0)
    train.add_argument("--checkpoint-every", type=int, default=500)
    train.add_argument("--validate-every", type=int, default=0, help="steps between validations (0 = never)")
    train.add_argument("--precise-bn", type=int, help="batches for re-estimating BN statistics at the end "
                                                      "(default: the size's recipe, 0 for full)")
    train.add_argument("--sync-bn", action="store_true", help="SyncBatchNorm across torchrun processes "
                                                                 "(CUDA only)")
    train.add_argument("--no-augment", action="store_true")
    train.add_argument("--image-rotation", type=float, help="largest in-plane image turn in degrees (default: the "
                                                            "size's recipe, 5.4 for full, 0 for tiny and small)")
    train.add_argument("--workers", type=int, default=0)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    recipe = train.add_argument_group("camera-stream recipe (defaults: the size's recipe; see README)")
    recipe.add_argument("--lr-scale", action="append", default=None, metavar="PART=FACTOR",
                        help="learning-rate factor of one part (image_backbone, view_transform, lidar_encoder, fuser, "
                             "decoder, neck, head); repeatable")
    recipe.add_argument("--init-from", metavar="CKPT", help="start from the matching tensors of another run's "
                                                            "checkpoint (e.g. a CenterPoint run for GA-HF)")
    recipe.add_argument("--freeze-loaded", action="store_true", help="keep the tensors loaded by --init-from fixed")
    recipe.add_argument("--frustum-z", type=float, nargs=2, metavar=("Z0", "Z1"),
                        help="z slab (ego, metres) of lifted camera points (config camera.frustum_z)")
    recipe.add_argument("--depth-loss-weight", type=float,
                        help="weight of the LiDAR depth supervision (config camera.depth_loss_weight; 0 = off)")
    recipe.add_argument("--image-weights", metavar="FILE",
                        help="local torchvision ResNet-50 state dict for the image backbone (config camera.weights)")

    test = commands.add_parser("test", help="write the nuScenes submission of a split")
    test.add_argument("--checkpoint", required=True)
    test.add_argument("--data", required=True)
    test.add_argument("--split", required=True)
    test.add_argument("--out", required=True, help="results JSON")
    test.add_argument("--batch-size", type=int, default=2)
    test.add_argument("--workers", type=int, default=0)
    test.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    test.add_argument("--evaluate", action="store_true", help="also print mAP / NDS from the eval package and the "
                                                               "camera contribution of a fusion model")
    test.add_argument("--ablate", choices=("camera", "lidar"), help="zero this stream's BEV (recorded in the "
                                                                    "submission's meta)")

    attention = commands.add_parser("attention", help="draw DA-WCM's mean spatial map M_s")
    attention.add_argument("--checkpoint", required=True)
    attention.add_argument("--data", required=True)
    attention.add_argument("--split", help="split to draw samples from (default DATASET_val)")
    attention.add_argument("--samples", type=int, default=50)
    attention.add_argument("--out", required=True, help="PNG")
    attention.add_argument("--device", choices=("cpu", "cuda"), default="cpu")

    show = commands.add_parser("show", help="draw one sample's fisheye views and BEV with boxes")
    show.add_argument("--checkpoint", required=True)
    show.add_argument("--data", required=True)
    show.add_argument("--sample", required=True, help="sample token")
    show.add_argument("--score", type=float, default=0.3, help="lowest score of a drawn prediction")
    show.add_argument("--out", required=True, help="PNG")
    show.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    return parser


def _add_config_arguments(parser) -> None:
    parser.add_argument("--config", required=True, help=f"one of {', '.join(VARIANTS)}, or a YAML config file")
    parser.add_argument("--dataset", choices=sorted(DATASETS), help="dataset preset (named configs)")
    parser.add_argument("--size", choices=list(SIZES), help="model size (named configs)")


def resolve_config(args) -> DetectorConfig:
    """The config named by ``--config/--dataset/--size`` or read from a config file."""
    if args.config in VARIANTS:
        if args.dataset is None or args.size is None:
            raise UserError(f"--config {args.config} needs --dataset and --size")
        config = build_config(args.config, args.dataset, args.size)
    elif args.config.endswith((".yaml", ".yml")) or Path(args.config).exists():
        if args.dataset is not None or args.size is not None:
            raise UserError(f"{args.config}: --dataset/--size come from the config file, not the command line")
        try:
            config = load_config_file(args.config)
        except ConfigError as error:
            raise UserError(str(error)) from None
    else:
        raise UserError(f"--config: unknown config {args.config!r}; choose from {', '.join(VARIANTS)} or a YAML file")
    weights = config.camera.weights if config.camera is not None else None
    if weights is not None and not Path(weights).is_file():
        raise UserError(f"{weights}: image backbone weights file not found (field camera.weights)")
    return config


def recipe_config(config: DetectorConfig, args) -> DetectorConfig:
    """``config`` with the camera fields set by ``--frustum-z``, ``--depth-loss-weight`` and ``--image-weights``."""
    import dataclasses

    changes = {key: value for key, value in (("frustum_z", args.frustum_z),
                                             ("depth_loss_weight", args.depth_loss_weight),
                                             ("weights", args.image_weights)) if value is not None}
    if not changes:
        return config
    if config.camera is None:
        raise UserError(f"--{next(iter(changes)).replace('_', '-')}: config {config.name} has no camera stream")
    camera = dataclasses.replace(config.camera, **{k: tuple(v) if k == "frustum_z" else v for k, v in changes.items()})
    if args.image_weights is not None and not Path(args.image_weights).is_file():
        raise UserError(f"{args.image_weights}: image backbone weights file not found (--image-weights)")
    return dataclasses.replace(config, camera=camera)


def lr_scale_argument(values: list[str] | None, default: tuple) -> tuple[tuple[str, float], ...]:
    """``--lr-scale PART=FACTOR`` values as ``((part, factor), ...)`` (the recipe's when none is given)."""
    from fusion.training.loop import check_lr_scale

    if not values:
        return tuple(default)
    pairs = []
    for value in values:
        name, sep, factor = value.partition("=")
        try:
            pairs.append((name, float(factor)))
        except ValueError:
            raise UserError(f"--lr-scale: expected PART=FACTOR, got {value!r}") from None
        if not sep:
            raise UserError(f"--lr-scale: expected PART=FACTOR, got {value!r}")
    try:
        check_lr_scale(tuple(pairs))
    except ValueError as error:
        raise UserError(f"--{error}") from None
    return tuple(pairs)


def build_model(config: DetectorConfig, source: str | None = None):
    """The detector of ``config``; construction errors become one-line user errors naming ``source`` (or the
    image backbone weights file that is not a weights-only state dict: it is refused, never unpickled)."""
    from fusion.models.detector import Detector

    try:
        return Detector(config)
    except (pickle.UnpicklingError, EOFError) as error:
        raise UserError(f"{config.camera.weights}: not a weights-only state dict, refused (field camera.weights: "
                        f"{str(error).splitlines()[0]})") from None
    except (ValueError, RuntimeError) as error:
        raise UserError(f"{source or 'config ' + config.name}: {error}") from None


def _params(args) -> int:
    from fusion.models.detector import count_parameters

    config = resolve_config(args)
    model = build_model(config, args.config)
    print(f"config: {config.name}  dataset: {config.dataset}  size: {config.size}")
    width = max(len(name) for name, _ in model.named_children())
    for name, part in model.named_children():
        count = count_parameters(part)
        if count:
            print(f"  {name:<{width}}  {count:>12,d}")
    print(f"parameters: {count_parameters(model)}")
    return 0


def _store_dataset(root, split, config, augment=None, tokens=None):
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


def _train(args) -> int:
    import torch

    from fusion.data.dataset import Augmentation
    from fusion.inference import validation_metrics
    from fusion.training.loop import CHECKPOINT, TrainOptions, train

    config = recipe_config(resolve_config(args), args)
    model = build_model(config, args.config)  # reject a bad config before any data is read
    recipe = TRAINING[config.size]
    lr_scale = lr_scale_argument(args.lr_scale, recipe.get("lr_scale", ()))
    if args.init_from is not None:
        read_checkpoint(args.init_from)  # a missing or unreadable first stage stops the run before any data is read
    if args.freeze_loaded and args.init_from is None:
        raise UserError("--freeze-loaded: needs --init-from")
    if args.device == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA device is available")
    if args.sync_bn and args.device != "cuda":
        raise UserError("--sync-bn: torch's SyncBatchNorm runs on CUDA devices only; train on the CPU without it")
    split = args.split or f"{config.dataset}_train"
    rotation = recipe["image_rotation"] if args.image_rotation is None else math.radians(args.image_rotation)
    augment = None if args.no_augment else Augmentation(image_rotation=rotation)
    dataset = _store_dataset(args.data, split, config, augment)
    validation = None
    val_split = args.val_split or f"{config.dataset}_val"
    try:
        validation = _store_dataset(args.data, val_split, config) if args.validate_every else None
    except UserError:
        if args.val_split:
            raise
    processes = int(os.environ.get("WORLD_SIZE", "1"))
    if len(dataset) < args.batch_size * processes:
        raise UserError(f"--batch-size: split {split!r} has {len(dataset)} frames, fewer than one batch of "
                        f"{args.batch_size} x {processes} process(es)")
    check_writable_folder(args.out, "training run (--out)")   # before any step, not at the first checkpoint
    if args.resume:
        check_resumable(Path(args.out) / CHECKPOINT, model)
    device = _distributed(args.device)
    steps = args.max_steps or args.epochs * max(1, len(dataset) // (args.batch_size * processes))
    options = TrainOptions(total_steps=steps, batch_size=args.batch_size,
                           lr=recipe["lr"] if args.lr is None else args.lr, weight_decay=args.weight_decay,
                           warmup_steps=recipe["warmup_steps"] if args.warmup_steps is None else args.warmup_steps,
                           grad_clip=args.grad_clip,
                           checkpoint_every=args.checkpoint_every, validate_every=args.validate_every,
                           seed=args.seed, workers=args.workers, device=device,
                           precise_bn_batches=recipe["precise_bn_batches"] if args.precise_bn is None
                           else args.precise_bn, sync_bn=args.sync_bn, lr_scale=lr_scale,
                           init_from=args.init_from, freeze_loaded=args.freeze_loaded)

    def validate(model, step):
        if torch.distributed.is_initialized() and torch.distributed.get_rank() != 0:
            return {}
        return validation_metrics(model, validation, args.data, val_split, config.dataset, args.batch_size, device)

    rank = torch.distributed.get_rank() if torch.distributed.is_initialized() else 0
    try:
        result = train(config, dataset, args.out, options, resume=args.resume,
                       validate=validate if validation is not None else None)
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    if rank == 0:  # the one process that wrote the run folder reports it
        last = result["history"][-1] if result["history"] else {}
        print(f"step {result['step']}/{steps}  loss {last.get('loss/total', float('nan')):.4f}  -> {args.out}")
    return 0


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


def load_trained_model(path: str, device: str = "cpu"):
    """Detector and config from a ``fusionkit train`` checkpoint (``weights_only=True``)."""
    from fusion.config import config_from_dict

    state = read_checkpoint(path, device)
    try:
        config = config_from_dict(state["config"])
    except (TypeError, ValueError, AttributeError) as error:
        raise UserError(f"{path}: field 'config': not a detector config ({error})") from None
    if config.camera is not None and config.camera.weights is not None:  # the trained weights replace them
        import dataclasses

        config = dataclasses.replace(config, camera=dataclasses.replace(config.camera, weights=None))
    model = build_model(config).to(device)
    model.load_state_dict(state["model"])
    return model.eval(), config


def _test(args) -> int:
    import torch

    from fusion.diagnostics import camera_diagnostics
    from fusion.inference import evaluate_submission, predict_submission

    if args.device == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA device is available")
    model, config = load_trained_model(args.checkpoint, args.device)
    if args.ablate == "camera" and config.camera is None or args.ablate == "lidar" and config.lidar is None:
        raise UserError(f"--ablate {args.ablate}: config {config.name} has no {args.ablate} stream")
    dataset = _store_dataset(args.data, args.split, config)
    submission = predict_submission(model, dataset, args.batch_size, args.device, args.workers, ablate=args.ablate)
    atomic_write_text(args.out, json.dumps(submission))
    count = sum(len(boxes) for boxes in submission["results"].values())
    print(f"{len(submission['results'])} samples, {count} boxes -> {args.out}")
    if model.view_transform is not None:  # depth diagnostics of a lifted camera (CMT lifts none)
        figures = camera_diagnostics(model, dataset, args.batch_size, args.device)
        print(f"camera depth: entropy {figures['depth_entropy']:.3f}  median error {figures['depth_error']:.2f} m "
              f"(best constant {figures['depth_error_constant']:.2f} m, ratio {figures['depth_error_ratio']:.2f})  "
              f"lifted mass outside the grid {figures['outside_mass']:.1%}")
    if args.evaluate:
        from eval.api import load_ground_truth, resolve_config

        ground_truth = load_ground_truth(args.data, resolve_config(config.dataset), args.split)  # once for all three
        result = evaluate_submission(submission, ground_truth, args.split, config.dataset)
        print(f"mAP {result.mean_ap:.4f}  NDS {result.nd_score:.4f}")
        print("AP: " + "  ".join(f"{name} {value:.4f}" for name, value in result.mean_dist_aps.items()))
        if args.ablate is None and config.camera is not None and config.lidar is not None:
            for stream in ("camera", "lidar"):
                ablated = evaluate_submission(predict_submission(model, dataset, args.batch_size, args.device,
                                                                 args.workers, progress=False, ablate=stream),
                                              ground_truth, args.split, config.dataset)
                print(f"{stream} contribution (full minus {stream} zeroed): mAP {result.mean_ap - ablated.mean_ap:+.4f}"
                      f"  NDS {result.nd_score - ablated.nd_score:+.4f}")
    return 0


def _attention(args) -> int:
    import numpy as np
    import torch

    from fusion.batch import collate
    from fusion.visualize import attention_figure

    model, config = load_trained_model(args.checkpoint, args.device)
    if config.fusion != "da_wcm":
        raise UserError(f"{args.checkpoint}: config {config.name} has no DA-WCM (fusion {config.fusion!r})")
    if args.samples < 1:
        raise UserError("--samples: must be at least 1")
    dataset = _store_dataset(args.data, args.split or f"{config.dataset}_val", config)
    count = min(args.samples, len(dataset))
    total = None
    with torch.no_grad():
        for index in range(count):
            model.predict(collate([dataset.load(index, 0)]).to(args.device))
            spatial = model.spatial_attention()[0, 0].double().cpu().numpy()
            total = spatial if total is None else total + spatial
    attention_figure(total / count, model.grid, f"{config.name}: mean $M_s$ over {count} samples", args.out)
    print(f"mean M_s over {count} samples: min {np.min(total / count):.3f} max {np.max(total / count):.3f} "
          f"-> {args.out}")
    return 0


def _show(args) -> int:
    import cv2
    import numpy as np

    from fusion.batch import collate
    from fusion.data.store import calibkit_camera
    from fusion.visualize import scene_figure

    model, config = load_trained_model(args.checkpoint, args.device)
    dataset = _store_dataset(args.data, None, config, tokens=[args.sample])
    sample = dataset.load(0, 0)
    prediction = model.predict(collate([sample]).to(args.device))[0]
    keep = prediction["scores"] >= args.score
    frame = dataset.index.frame(args.sample)
    views = []
    for record in frame.cameras[: config.camera.num_cameras if config.camera else 2]:
        image = cv2.imread(str(record.filename), cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"{record.filename}: image missing or unreadable")
        if record.window is not None:  # a pre-cropped image goes back to its place in the calibrated source image
            x0, y0, w, h = record.window
            canvas = np.zeros((record.source_size[1], record.source_size[0], 3), image.dtype)
            canvas[y0:y0 + h, x0:x0 + w] = image[:h, :w]
            image = canvas
        views.append((record.channel, cv2.cvtColor(image, cv2.COLOR_BGR2RGB),
                      calibkit_camera(record.camera_model, record.channel), record.cam_to_ego))
    scene_figure(views, sample.points.numpy(), model.grid, sample.boxes.numpy(),
                 prediction["boxes"][keep].cpu().numpy(), f"{config.name}: {args.sample}", args.out)
    print(f"{int(keep.sum())} predictions, {len(sample.boxes)} ground-truth boxes -> {args.out}")
    return 0


def _main(argv) -> int:
    from fusion.data.store import StoreError

    args = _parser().parse_args(argv)
    commands = {"params": _params, "train": _train, "test": _test, "attention": _attention, "show": _show}
    try:
        return commands[args.command](args)
    except StoreError as error:  # found while reading frames, after the store itself opened fine
        raise UserError(str(error)) from None
