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
    model.eval()
    config = model.config
    previous, model.ablate = model.ablate, ablate
    try:
        results = _predict(model, dataset, batch_size, device, workers, progress)
    finally:
        model.ablate = previous
    meta = {"use_camera": config.camera is not None and ablate != "camera",
            "use_lidar": config.lidar is not None and ablate != "lidar", "use_radar": False,
            "use_map": False, "use_external": False}
    if ablate is not None:
        meta["ablation"] = ablate
    return {"meta": meta, "results": results}


def _predict(model: Detector, dataset, batch_size: int, device: str, workers: int, progress: bool) -> dict:
    config = model.config
    loader = DataLoader(dataset, batch_sampler=sequential_batches(len(dataset), batch_size), collate_fn=collate,
                        num_workers=workers)
    results = {}
    for batch in tqdm(loader, desc="predict", disable=not progress):
        for token, prediction in zip(batch.tokens, model.predict(batch.to(device))):
            order = torch.argsort(prediction["scores"], descending=True)[:MAX_BOXES_PER_SAMPLE]
            frame = dataset.index.frame(token)
            boxes = boxes_to_global(prediction["boxes"][order].cpu().double().numpy(), frame.ego_to_global)
            results[token] = [{"sample_token": token, **box, "detection_name": config.class_names[int(label)],
                               "detection_score": float(score), "attribute_name": ""}
                              for box, label, score in zip(boxes, prediction["labels"][order].tolist(),
                                                           prediction["scores"][order].tolist())]
    return results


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
    ``NDS <sector>``.
    """
    from eval.api import load_ground_truth, resolve_config
    from fusion.diagnostics import camera_diagnostics

    ground_truth = load_ground_truth(str(store), resolve_config(preset), split)  # read once for every ablation

    def metrics(ablate):
        result = evaluate_submission(predict_submission(model, dataset, batch_size, device, progress=progress,
                                                        ablate=ablate), ground_truth, split, preset, sectors)
        row = {"mAP": result.mean_ap, "NDS": result.nd_score, **result.nds_variants}
        row.update({f"AP {name}": value for name, value in result.mean_dist_aps.items()})
        if ablate is None and sectors:
            row.update({f"NDS {name}": subset.nd_score for name, subset in result.sectors.items()})
        return row

    row = metrics(None)
    if model.image_backbone is not None and model.lidar_encoder is not None:
        for stream in ("camera", "lidar"):
            ablated = metrics(stream)
            row.update({f"{stream}_contribution/{key}": row[key] - value for key, value in ablated.items()})
    if model.view_transform is not None:  # depth diagnostics of a lifted camera (CMT lifts none)
        row.update({f"camera/{key}": value for key, value in
                    camera_diagnostics(model, dataset, batch_size, device).items()})
    return row
