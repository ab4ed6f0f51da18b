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


def _sequential(size: int, batch_size: int):
    return [[(i, 0) for i in range(start, min(size, start + batch_size))] for start in range(0, size, batch_size)]


@torch.no_grad()
def predict_submission(model: Detector, dataset, batch_size: int = 2, device: str = "cpu", workers: int = 0,
                       progress: bool = True) -> dict:
    """``{"meta": ..., "results": {sample_token: [box, ...]}}`` for every frame of ``dataset`` (a StoreDataset)."""
    model.eval()
    config = model.config
    loader = DataLoader(dataset, batch_sampler=_sequential(len(dataset), batch_size), collate_fn=collate,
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
    meta = {"use_camera": config.camera is not None, "use_lidar": config.lidar is not None, "use_radar": False,
            "use_map": False, "use_external": False}
    return {"meta": meta, "results": results}


def evaluate_submission(submission: dict, store: str | Path, split: str, preset: str, sectors: int | None = None):
    """Evaluate in-process with the eval package (the dataset's preset); returns its EvaluationResult."""
    from eval.api import evaluate

    return evaluate(str(store), submission, preset=preset, split=split, sectors=sectors)
