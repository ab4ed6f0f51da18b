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
import importlib

# public name -> defining module; imported on first use, so that ``import eval.devkit_bridge`` (run in the devkit's
# numpy<2 environment) and the command-line start-up load only what they need
_EXPORTS = {"evaluate": "eval.api", "load_ground_truth": "eval.api", "load_submission": "eval.api",
            "EvalConfig": "eval.config", "load_config": "eval.config", "EvalInputError": "eval.errors",
            "EvaluationResult": "eval.metrics", "PRESET_NAMES": "eval.presets", "preset": "eval.presets",
            "RangeBands": "eval.subsets", "Sectors": "eval.subsets"}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name == "__version__":
        from calibkit.cli_support import toolkit_version

        return toolkit_version()
    if name not in _EXPORTS:
        raise AttributeError(f"module 'eval' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *_EXPORTS, "__version__"])
