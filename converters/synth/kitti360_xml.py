"""KITTI-360 ``data_3d_bboxes`` XML (OpenCV FileStorage layout of the released files).

Each ``<objectN>`` holds a unit-cube mesh and ``transform = [R diag(l, w, h) | T]`` (world frame); ``semanticId`` is
the label's kittiId; static objects have ``timestamp`` -1, dynamic ones one element per frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converters.synth.geometry import KITTI360_UNIT_CUBE, rotation_z

FACES = (0, 2, 1, 2, 3, 1, 4, 6, 5, 6, 7, 5, 4, 5, 1, 5, 0, 1, 7, 6, 2, 6, 3, 2, 5, 7, 0, 7, 2, 0, 1, 3, 4, 3, 6, 4)
LEVEL_MAX = "10."


@dataclass(frozen=True)
class XmlBox:
    label: str             # label-tool text (label name without spaces)
    semantic_id: int       # kittiId
    instance_id: int
    timestamp: int         # frame, or -1 for static objects
    dynamic_seq: int       # -1 for static objects
    start_frame: int
    end_frame: int
    centre: np.ndarray     # (3,) world
    size: np.ndarray       # (3,) l, w, h
    yaw: float
    level_min: float


def box_transform(centre, size, yaw) -> np.ndarray:
    """4x4 ``[R diag(l, w, h) | T; 0 0 0 1]``."""
    out = np.eye(4)
    out[:3, :3] = rotation_z(yaw) @ np.diag(size)
    out[:3, 3] = centre
    return out


def _matrix(name, rows, cols, dt, lines):
    body = "\n".join("      " + line for line in lines)
    return (f'  <{name} type_id="opencv-matrix">\n    <rows>{rows}</rows>\n    <cols>{cols}</cols>\n'
            f"    <dt>{dt}</dt>\n    <data>\n{body}</data></{name}>\n")


def _float_lines(values, per_line):
    text = [f"{v:.8e}" for v in values]
    return [" ".join(text[i:i + per_line]) for i in range(0, len(text), per_line)]


_VERTICES = _matrix("vertices", 8, 3, "f", _float_lines(KITTI360_UNIT_CUBE.reshape(-1), 4))
_FACES = _matrix("faces", 12, 3, "u", [" ".join(map(str, FACES[:33])), " ".join(map(str, FACES[33:]))])


def format_bboxes(boxes: list[XmlBox]) -> str:
    """The whole XML document."""
    out = ['<?xml version="1.0"?>\n<opencv_storage>\n']
    for index, box in enumerate(boxes):
        dynamic = box.timestamp >= 0
        transform = box_transform(box.centre, box.size, box.yaw).reshape(-1)
        out.append(
            f"<object{index + 1}>\n  <index>{index}</index>\n  <label>{box.label}</label>\n"
            f"  <category>instance</category>\n  <level_min>{box.level_min:.16e}</level_min>\n"
            f"  <level_max>{LEVEL_MAX}</level_max>\n  <dynamic>{int(dynamic)}</dynamic>\n"
            f"  <dynamicSeq>{box.dynamic_seq if dynamic else -1}</dynamicSeq>\n"
            f"  <dynamicIdx>{box.timestamp if dynamic else -1}</dynamicIdx>\n  <timestamp>{box.timestamp}</timestamp>\n"
            f"  <semanticId>{box.semantic_id}</semanticId>\n  <instanceId>{box.instance_id}</instanceId>\n"
            f"  <start_frame>{box.start_frame}</start_frame>\n  <end_frame>{box.end_frame}</end_frame>\n"
            + _matrix("transform", 4, 4, "f", [" ".join(f"{v:.8e}" for v in transform)]) + _VERTICES + _FACES
            + f"</object{index + 1}>\n")
    out.append("</opencv_storage>\n")
    return "".join(out)
