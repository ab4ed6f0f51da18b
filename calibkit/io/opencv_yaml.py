"""camodocal-style camera YAML in OpenCV FileStorage syntax (``%YAML:1.0``), e.g. KITTI-360 ``image_0X.yaml``.

Supported ``model_type`` values: ``MEI`` (KITTI-360's fisheyes), ``KANNALA_BRANDT`` and ``PINHOLE``.  The
``%YAML:1.0`` directive that ``yaml.safe_load`` rejects is dropped before parsing.
"""
from __future__ import annotations

import re

import yaml

from calibkit.errors import CalibrationError
from calibkit.models import MEI, KannalaBrandt, Pinhole

_SCHEMAS = {
    "MEI": (MEI, {"mirror_parameters": ("xi",), "distortion_parameters": ("k1", "k2", "p1", "p2"),
                  "projection_parameters": ("gamma1", "gamma2", "u0", "v0")}),
    "KANNALA_BRANDT": (KannalaBrandt, {"projection_parameters": ("k2", "k3", "k4", "k5", "mu", "mv", "u0", "v0")}),
    "PINHOLE": (Pinhole, {"distortion_parameters": ("k1", "k2", "p1", "p2"),
                          "projection_parameters": ("fx", "fy", "cx", "cy")}),
}
_KB_NAMES = {"k2": "k1", "k3": "k2", "k4": "k3", "k5": "k4", "mu": "fx", "mv": "fy", "u0": "cx", "v0": "cy"}


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key repeated within one mapping (``safe_load`` keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _value in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                repeated = key in seen
            except TypeError:            # an unhashable key: the base class says so
                break
            if repeated:
                raise yaml.constructor.ConstructorError(None, None, f"found key {key!r} twice",
                                                        key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_yaml(text: str):
    """``yaml.safe_load`` with a repeated key refused (a ``yaml.YAMLError``); a document nested so deeply that the
    parser runs out of stack is one too."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except RecursionError:
        raise yaml.YAMLError("nested too deeply") from None


def looks_like_opencv_yaml(text: str) -> bool:
    return text.lstrip().startswith("%YAML:") or re.search(r"^\s*model_type\s*:", text, re.M) is not None


def line_of(text: str, key: str) -> int | None:
    """1-based line of the first ``key:`` (YAML, at a line start) or ``"key":`` (JSON) in ``text``."""
    match = (re.search(rf"^\s*{re.escape(key)}\s*:", text, re.M)
             or re.search(rf'"{re.escape(key)}"\s*:', text))
    return text.count("\n", 0, match.start()) + 1 if match else None


def where(path, text, key) -> str:
    line = line_of(text, key)
    return f"{path}:{line}" if line else str(path)


def parse_opencv_yaml(text: str, path: str = "<text>", tangential: bool = True):
    """Camera from camodocal YAML text. ``tangential`` applies to MEI (False = KITTI-360's radial-only)."""
    text = text.replace("\r\n", "\n")
    body, directives = re.subn(r"\A\s*%YAML[: ]\d+\.\d+[^\n]*\n", "", text, count=1)
    body = re.sub(r":(?=[^\s])", ": ", body)  # OpenCV allows "key:value"
    try:
        document = load_yaml(body)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = f":{mark.line + 1 + directives}" if mark else ""
        raise CalibrationError(f"{path}{line}: not valid YAML ({getattr(error, 'problem', error)})") from None
    if not isinstance(document, dict):
        raise CalibrationError(f"{path}: expected a mapping of calibration fields")
    model_type = str(document.get("model_type", "")).upper()
    if model_type not in _SCHEMAS:
        raise CalibrationError(f"{where(path, text, 'model_type')}: model_type: unknown camera model "
                               f"{document.get('model_type')!r} (supported: {', '.join(_SCHEMAS)})")
    cls, groups = _SCHEMAS[model_type]
    values = {}
    for key in ("image_width", "image_height"):
        values[key] = _number(document.get(key), path, text, key)
    for group, names in groups.items():
        block = document.get(group)
        if not isinstance(block, dict):
            raise CalibrationError(f"{where(path, text, group)}: {group}: missing or not a mapping")
        for name in names:
            values[name] = _number(block.get(name), path, text, name)
    width, height = values.pop("image_width"), values.pop("image_height")
    if model_type == "KANNALA_BRANDT":
        values = {_KB_NAMES[name]: value for name, value in values.items()}
    extra = {"tangential": tangential} if cls is MEI else {}
    try:
        return cls(**values, width=width, height=height, **extra)
    except CalibrationError as error:
        field = str(error).split(":", 1)[0]
        raise CalibrationError(f"{where(path, text, field)}: {error}") from None


def _number(value, path, text, key):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        shown = "missing" if value is None else f"not a number ({value!r})"
        raise CalibrationError(f"{where(path, text, key)}: {key}: {shown}")
    return value


def format_opencv_yaml(camera: MEI, name: str = "camera") -> str:
    """camodocal MEI YAML (``%YAML:1.0``), the layout of KITTI-360's ``image_0X.yaml``; no skew."""
    if not isinstance(camera, MEI) or camera.skew != 0:
        raise CalibrationError("camodocal YAML is written for skew-free MEI cameras only")
    return (f"%YAML:1.0\nmodel_type: MEI\ncamera_name: {name}\nimage_width: {camera.width}\n"
            f"image_height: {camera.height}\nmirror_parameters:\n   xi: {camera.xi:.16e}\n"
            f"distortion_parameters:\n   k1: {camera.k1:.16e}\n   k2: {camera.k2:.16e}\n   p1: {camera.p1:.16e}\n"
            f"   p2: {camera.p2:.16e}\nprojection_parameters:\n   gamma1: {camera.gamma1:.16e}\n"
            f"   gamma2: {camera.gamma2:.16e}\n   u0: {camera.u0:.16e}\n   v0: {camera.v0:.16e}\n")
