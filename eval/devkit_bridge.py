"""Register a converted store's classes, attributes and colours with nuscenes-devkit 1.2.0, so that the stock
``NuScenes.render_sample``, ``DetectionEval`` and the split's ground truth work on it (docs/ecosystem.md §4).

For the devkit's own environment (it pins numpy<2): this module imports only the standard library and the devkit,
and ``import eval.devkit_bridge`` does not import the rest of ``eval``.

    from nuscenes import NuScenes
    from eval.devkit_bridge import register_store, split_ground_truth
    nusc = NuScenes("v1.0-kitti360", dataroot="store/")
    register_store(nusc)
    nusc.render_sample(nusc.sample[0]["token"])           # cameras drawn with the pinhole approximation
    gt = split_ground_truth(nusc, "kitti360_val")          # what load_gt gives for the devkit's own splits
    DetectionEval(nusc, config, "results.json", "kitti360_val", "out/").main()

The devkit keeps its vocabulary in module-level lists, so registering replaces nuScenes' detection classes and
attributes by the store's for the whole process; the category names of a store are its class names.
"""
from __future__ import annotations

# matplotlib's tab10 as 0-255 RGB, the devkit's colour-map format
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def register_store(nusc, classes: list[str] | None = None) -> list[str]:
    """Make the devkit treat the categories of ``nusc`` (a loaded store) as its detection classes: detection and
    attribute names, the category -> class mapping, pretty names, curve colours and the render colour map.
    ``classes``: the categories to evaluate (default all; a ``DetectionConfig`` needs a ``class_range`` for each).
    Returns the classes."""
    from nuscenes.eval.common import loaders
    from nuscenes.eval.detection import constants

    categories = [category["name"] for category in nusc.category]
    unknown = sorted(set(classes or ()) - set(categories))
    if unknown:
        raise ValueError(f"classes {unknown} are not categories of the store ({', '.join(categories)})")
    classes = list(classes) if classes is not None else categories
    attributes = [attribute["name"] for attribute in nusc.attribute]
    constants.DETECTION_NAMES[:] = classes
    constants.ATTRIBUTE_NAMES[:] = attributes
    for index, name in enumerate(categories):
        constants.PRETTY_DETECTION_NAMES.setdefault(name, name.replace("_", " ").title())
        constants.DETECTION_COLORS.setdefault(name, "C%d" % (index % 10))
        nusc.colormap.setdefault(name, PALETTE[index % len(PALETTE)])
    known = frozenset(classes)
    loaders.category_to_detection_name = lambda category: category if category in known else None
    return classes


def split_ground_truth(nusc, split: str, box_cls=None):
    """The devkit's ``EvalBoxes`` of a split of the store's ``splits.json`` (the stock ``load_gt`` only knows the
    nuScenes splits; ``DetectionEval`` itself reads custom splits)."""
    from nuscenes.eval.common.loaders import load_gt_of_sample_tokens
    from nuscenes.eval.detection.data_classes import DetectionBox
    from nuscenes.utils.splits import get_scenes_of_custom_split

    scenes = set(get_scenes_of_custom_split(split, nusc))
    scene_of = {scene["token"]: scene["name"] for scene in nusc.scene}
    tokens = [sample["token"] for sample in nusc.sample if scene_of[sample["scene_token"]] in scenes]
    return load_gt_of_sample_tokens(nusc, tokens, box_cls or DetectionBox)
