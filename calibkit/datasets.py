"""Facts about the three datasets that the converters, the detector and the evaluator share (docs/store-format.md
§4): the class names, which are the store's category names in their table order, and the attribute vocabularies."""
from __future__ import annotations

CLASSES = {
    "kitti360": ("car", "truck", "trailer", "bus", "bicycle", "motorcycle", "pedestrian", "pole", "object",
                 "traffic_sign"),
    "fisheye3dod": ("Car", "Van", "Truck", "Bus", "Pedestrian", "Cyclist"),
    "dur360bev": ("car", "cyclist", "pedestrian"),
}
ATTRIBUTES = {
    "kitti360": ("dynamic.static", "dynamic.dynamic", "category.stuff", "category.instance"),  # FishBEVOD's
    "fisheye3dod": ("pedestrian.moving", "cycle.with_rider", "vehicle.moving"),  # vocabulary only: no box has one
    "dur360bev": (),
}
