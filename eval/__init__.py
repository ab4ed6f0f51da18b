"""nuScenes-devkit-identical 3D detection evaluation with NDS variants, sector/range breakdowns and leaderboards.

    import eval
    gt = eval.load_ground_truth("gt.json", eval.preset("kitti360"))      # once, e.g. before a training loop
    result = eval.evaluate(gt, "results.json", preset="kitti360", sectors=4)
    result.mean_ap, result.nd_score, result.nds_variants["NDS_3"], result.sectors["Left"].nd_score

Numbers equal nuscenes-devkit 1.2.0's (`metrics_summary.json` keys) for any class vocabulary; the devkit's
name-keyed rules are configuration (``nan_metrics``, ``yaw_periods``, ``bike_rack_classes``).  Frames: submission
and GT boxes are in the global frame (nuScenes convention); sector azimuths are measured in the ego frame
(x forward, y left, z up).  JSON outputs write NaN as ``null``.
"""
from eval.api import evaluate, load_ground_truth, load_submission
from eval.config import EvalConfig, load_config
from eval.errors import EvalInputError
from eval.metrics import EvaluationResult
from eval.presets import PRESET_NAMES, preset
from eval.subsets import RangeBands, Sectors

__all__ = [
    "EvalConfig",
    "EvalInputError",
    "EvaluationResult",
    "PRESET_NAMES",
    "RangeBands",
    "Sectors",
    "evaluate",
    "load_config",
    "load_ground_truth",
    "load_submission",
    "preset",
]

from calibkit.cli_support import toolkit_version as _toolkit_version

__version__ = _toolkit_version()
