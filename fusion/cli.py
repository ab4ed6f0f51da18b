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

from calibkit.cli_support import ArgumentParser, UserError, run_cli

from fusion import api
from fusion.api import load_trained_model
from fusion.config import DetectorConfig
from fusion.configs import DATASETS, SIZES, VARIANTS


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
    recipe.add_argument("--camera-only-loss-weight", type=float,
                        help="weight of the detection loss of a pass with the LiDAR BEV zeroed (fusion models; "
                             "config camera.camera_only_loss_weight; 0 = off)")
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
    """The config named by ``--config/--dataset/--size`` or read from a config file, with the camera fields of the
    recipe options a command has (``--frustum-z``, ``--depth-loss-weight``, ``--camera-only-loss-weight``,
    ``--image-weights``)."""
    camera_fields = {"frustum_z": getattr(args, "frustum_z", None),
                     "depth_loss_weight": getattr(args, "depth_loss_weight", None),
                     "camera_only_loss_weight": getattr(args, "camera_only_loss_weight", None),
                     "weights": getattr(args, "image_weights", None)}
    return api.detector_config(args.config, args.dataset, args.size, **camera_fields)


def lr_scale_argument(values: list[str] | None) -> tuple[tuple[str, float], ...] | None:
    """``--lr-scale PART=FACTOR`` values as ``((part, factor), ...)`` (None: the recipe's)."""
    if not values:
        return None
    pairs = []
    for value in values:
        name, sep, factor = value.partition("=")
        try:
            pairs.append((name, float(factor)))
        except ValueError:
            raise UserError(f"--lr-scale: expected PART=FACTOR, got {value!r}") from None
        if not sep:
            raise UserError(f"--lr-scale: expected PART=FACTOR, got {value!r}")
    return api.checked_lr_scale(pairs)


def _params(args) -> int:
    from fusion.models.detector import count_parameters

    config = resolve_config(args)
    model = api.build_model(config, args.config)
    print(f"config: {config.name}  dataset: {config.dataset}  size: {config.size}")
    width = max(len(name) for name, _ in model.named_children())
    for name, part in model.named_children():
        count = count_parameters(part)
        if count:
            print(f"  {name:<{width}}  {count:>12,d}")
    print(f"parameters: {count_parameters(model)}")
    return 0


def _train(args) -> int:
    config = resolve_config(args)
    result = api.train(config, args.data, args.out, split=args.split, val_split=args.val_split,
                       max_steps=args.max_steps, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                       weight_decay=args.weight_decay, warmup_steps=args.warmup_steps, grad_clip=args.grad_clip,
                       checkpoint_every=args.checkpoint_every, validate_every=args.validate_every,
                       precise_bn=args.precise_bn, sync_bn=args.sync_bn, augment=not args.no_augment,
                       image_rotation=args.image_rotation, workers=args.workers, seed=args.seed, device=args.device,
                       lr_scale=lr_scale_argument(args.lr_scale), init_from=args.init_from,
                       freeze_loaded=args.freeze_loaded, resume=args.resume, source=args.config)
    if result.rank == 0:  # the one process that wrote the run folder reports it
        last = result.history[-1] if result.history else {}
        print(f"step {result.step}/{result.total_steps}  loss {last.get('loss/total', float('nan')):.4f}  -> {args.out}")
    return 0


def _test(args) -> int:
    predictions = api.predict(args.checkpoint, args.data, args.split, args.out, batch_size=args.batch_size,
                              device=args.device, workers=args.workers, ablate=args.ablate, evaluate=args.evaluate)
    results = predictions.submission["results"]
    print(f"{len(results)} samples, {sum(len(boxes) for boxes in results.values())} boxes -> {args.out}")
    figures = predictions.diagnostics
    if figures is not None:
        print(f"camera depth: entropy {figures['depth_entropy']:.3f}  median error {figures['depth_error']:.2f} m "
              f"(best constant {figures['depth_error_constant']:.2f} m, ratio {figures['depth_error_ratio']:.2f})  "
              f"lifted mass outside the grid {figures['outside_mass']:.1%}")
    metrics = predictions.metrics
    if metrics is not None:
        print(f"mAP {metrics['mAP']:.4f}  NDS {metrics['NDS']:.4f}")
        print("AP: " + "  ".join(f"{key[3:]} {value:.4f}" for key, value in metrics.items() if key.startswith("AP ")))
        for stream in ("camera", "lidar"):
            if f"{stream}_contribution/NDS" in metrics:
                print(f"{stream} contribution (full minus {stream} zeroed): "
                      f"mAP {metrics[f'{stream}_contribution/mAP']:+.4f}  NDS {metrics[f'{stream}_contribution/NDS']:+.4f}")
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
    dataset = api.store_dataset(args.data, args.split or f"{config.dataset}_val", config)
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

    if not 0 <= args.score <= 1:
        raise UserError(f"--score: expected a score in [0, 1], got {args.score}")
    model, config = load_trained_model(args.checkpoint, args.device)
    dataset = api.store_dataset(args.data, None, config, tokens=[args.sample])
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
    title = (f"{config.name}: ground truth (green) and predictions scoring at least {args.score:g} (red), "
             f"sample {args.sample[:8]}")
    scene_figure(views, sample.points.numpy(), model.grid, sample.boxes.numpy(),
                 prediction["boxes"][keep].cpu().numpy(), title, args.out)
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
