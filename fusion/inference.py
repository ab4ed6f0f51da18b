"""Inference over a store split: the standard nuScenes detection submission (global frame) and its evaluation."""
from __future__ import annotations

from pathlib import Path

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from fusion.batch import collate
from fusion.data.poses import boxes_to_global
from fusion.models.detector import Detector

MAX_BOXES_PER_SAMPLE = 500


def sequential_batches(size: int, batch_size: int) -> list[list[tuple[int, int]]]:
    """Batches of ``(index, augmentation seed 0)`` over ``range(size)`` in order."""
    return [[(i, 0) for i in range(start, min(size, start + batch_size))] for start in range(0, size, batch_size)]


@torch.no_grad()
def predict_submission(model: Detector, dataset, batch_size: int = 2, device: str = "cpu", workers: int = 0,
                       progress: bool = True, ablate: str | None = None) -> dict:
    """``{"meta": ..., "results": {sample_token: [box, ...]}}`` for every frame of ``dataset`` (a StoreDataset).

    ``ablate`` (``"camera"`` or ``"lidar"``) zeroes that stream's BEV (:class:`Detector`); the submission's meta
    then says so (``"ablation"``) and no longer claims the stream.
    """
    return predict_submissions(model, dataset, (ablate,), batch_size, device, workers, progress)[ablate]


@torch.no_grad()
def predict_submissions(model: Detector, dataset, ablations=(None,), batch_size: int = 2, device: str = "cpu",
                        workers: int = 0, progress: bool = True, diagnostics=None) -> dict:
    """``{ablation: submission}`` for each of ``ablations`` (None, ``"camera"``, ``"lidar"``) from one pass over the
    frames: each batch's camera stream (or CMT's image tokens) and LiDAR BEV are computed once and decoded once per
    ablation. With a
    ``diagnostics`` accumulator (:class:`fusion.diagnostics.CameraDiagnostics`) the same camera stream feeds it."""
    model.eval()
    config = model.config
    loader = DataLoader(dataset, batch_sampler=sequential_batches(len(dataset), batch_size), collate_fn=collate,
                        num_workers=workers)
    results = {ablation: {} for ablation in ablations}
    previous, model.ablate = model.ablate, None
    try:
        for batch in tqdm(loader, desc="predict", disable=None if progress else True):  # None: off unless a TTY
            batch = batch.to(device)
            stream = model.camera_stream(batch) if model.view_transform is not None else None
            if diagnostics is not None and stream is not None:
                diagnostics.add(model, batch, stream)
            camera, lidar = model.stream_bevs(batch, stream)
            tokens = model.image_tokens(batch)
            for ablation in ablations:
                outputs = model.head_outputs_of(batch, _zeroed(camera, ablation == "camera"),
                                                _zeroed(lidar, ablation == "lidar"), _zeroed(tokens, ablation == "camera"))
                for token, prediction in zip(batch.tokens, model.head.decode(outputs)):
                    results[ablation][token] = _boxes(dataset, token, prediction, config.class_names)
    finally:
        model.ablate = previous
    submissions = {}
    for ablation in ablations:
        meta = {"use_camera": config.camera is not None and ablation != "camera",
                "use_lidar": config.lidar is not None and ablation != "lidar", "use_radar": False,
                "use_map": False, "use_external": False}
        if ablation is not None:
            meta["ablation"] = ablation
        submissions[ablation] = {"meta": meta, "results": results[ablation]}
    return submissions


def _zeroed(tensor: torch.Tensor | None, zero: bool) -> torch.Tensor | None:
    return torch.zeros_like(tensor) if zero and tensor is not None else tensor


def _boxes(dataset, token: str, prediction: dict, class_names) -> list[dict]:
    """A sample's submission boxes (global frame), best first, at most ``MAX_BOXES_PER_SAMPLE``."""
    order = torch.argsort(prediction["scores"], descending=True)[:MAX_BOXES_PER_SAMPLE]
    frame = dataset.index.frame(token)
    boxes = boxes_to_global(prediction["boxes"][order].cpu().double().numpy(), frame.ego_to_global)
    return [{"sample_token": token, **box, "detection_name": class_names[int(label)],
             "detection_score": float(score), "attribute_name": ""}
            for box, label, score in zip(boxes, prediction["labels"][order].tolist(),
                                         prediction["scores"][order].tolist())]


def evaluate_submission(submission: dict, store, split: str, preset: str, sectors: int | None = None):
    """Evaluate in-process with the eval package (the dataset's preset); ``store`` is the store's path or its
    ground truth already loaded (``eval.api.load_ground_truth``). Returns the EvaluationResult."""
    from eval.api import evaluate

    return evaluate(store, submission, preset=preset, split=split, sectors=sectors)


def validation_metrics(model: Detector, dataset, store: str | Path, split: str, preset: str, batch_size: int = 2,
                       device: str = "cpu", sectors: int | None = None, progress: bool = False) -> dict[str, float]:
    """Metrics of a split for the run's curves and reports.

    ``mAP``, ``NDS``, the NDS variants and ``AP <class>``; for a model with both streams, ``camera_contribution/<metric>`` (the
    full model's metric minus the metric with the camera BEV zeroed) and ``lidar_contribution/<metric>``; for a model
    with a camera, the depth diagnostics of :mod:`fusion.diagnostics` as ``camera/<name>``; with ``sectors``,
    ``NDS <sector>`` (and its contributions, ``camera_contribution/NDS <sector>``).
    """
    from eval.api import load_ground_truth, resolve_config
    from fusion.diagnostics import CameraDiagnostics

    ground_truth = load_ground_truth(str(store), resolve_config(preset), split)  # read once for every ablation
    both = model.image_backbone is not None and model.lidar_encoder is not None
    diagnostics = CameraDiagnostics() if model.view_transform is not None else None  # CMT lifts no camera
    submissions = predict_submissions(model, dataset, (None, "camera", "lidar") if both else (None,), batch_size,
                                      device, progress=progress, diagnostics=diagnostics)

    def metrics(ablate):
        result = evaluate_submission(submissions[ablate], ground_truth, split, preset, sectors)
        row = {"mAP": result.mean_ap, "NDS": result.nd_score, **result.nds_variants}
        row.update({f"AP {name}": value for name, value in result.mean_dist_aps.items()})
        if sectors:  # per sector for the ablations too: side-looking cameras can only help at the sides
            row.update({f"NDS {name}": subset.nd_score for name, subset in result.sectors.items()})
        return row

    row = metrics(None)
    if both:
        for stream in ("camera", "lidar"):
            ablated = metrics(stream)
            row.update({f"{stream}_contribution/{key}": row[key] - value for key, value in ablated.items()})
    if diagnostics is not None:
        row.update({f"camera/{key}": value for key, value in diagnostics.result().items()})
    return row
