"""The project's own calibration format (JSON or YAML), one schema for every model:

``{"model": "mei|ocam|kb|ds|eucm|pinhole", "width": W, "height": H, "parameters": {...}, "conventions": {...}}``
with the parameter names of the model classes; ``conventions`` states the frame and pixel conventions and is
informational on reading.
"""
from __future__ import annotations

import dataclasses
import json

import yaml

from calibkit.errors import CalibrationError
from calibkit.io.opencv_yaml import load_yaml, where
from calibkit.io.strict_json import unique_keys
from calibkit.models import MODELS, CameraModel


def camera_from_dict(document: dict, path: str = "<dict>", text: str = "") -> CameraModel:
    """Camera from the project's dictionary form; errors name ``path`` and, when ``text`` is given, the line."""
    if not isinstance(document, dict):
        raise CalibrationError(f"{path}: expected a mapping with 'model', 'width', 'height' and 'parameters'")
    name = document.get("model")
    if name not in MODELS:
        raise CalibrationError(f"{where(path, text, 'model')}: model: unknown camera model {name!r} "
                               f"(supported: {', '.join(MODELS)})")
    cls = MODELS[name]
    parameters = document.get("parameters")
    if not isinstance(parameters, dict):
        raise CalibrationError(f"{where(path, text, 'parameters')}: parameters: missing or not a mapping")
    known = {field.name: field for field in dataclasses.fields(cls)}
    values = {}
    for key, value in parameters.items():
        if key not in known or key in ("width", "height"):
            raise CalibrationError(f"{where(path, text, key)}: {key}: not a parameter of the {name} model")
        values[key] = tuple(value) if isinstance(value, list) else value
    for key in ("width", "height"):
        values[key] = document.get(key)
    missing = [field.name for field in known.values()
               if field.name not in values and field.default is dataclasses.MISSING]
    if missing:
        raise CalibrationError(f"{path}: parameters: missing {', '.join(missing)} for the {name} model")
    for key in ("width", "height"):
        if not isinstance(values[key], int) or isinstance(values[key], bool):
            raise CalibrationError(f"{where(path, text, key)}: {key}: expected a positive integer, "
                                   f"got {values[key]!r}")
    try:
        return cls(**values)
    except (CalibrationError, TypeError) as error:
        field = str(error).split(":", 1)[0]
        raise CalibrationError(f"{where(path, text, field)}: {error}") from None


def parse_project(text: str, path: str, suffix: str) -> CameraModel:
    """Camera from the project's JSON or YAML text; invalid syntax, a repeated key or nesting too deep for the
    parser is a CalibrationError naming ``path`` (and the line where known)."""
    try:
        document = json.loads(text, object_pairs_hook=unique_keys) if suffix == ".json" else load_yaml(text)
    except json.JSONDecodeError as error:
        raise CalibrationError(f"{path}:{error.lineno}: not valid JSON ({error.msg})") from None
    except RecursionError:
        raise CalibrationError(f"{path}: not valid JSON (nested too deeply)") from None
    except ValueError as error:
        raise CalibrationError(f"{path}: not valid JSON ({error})") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        problem = getattr(error, "problem", None) or str(error)
        raise CalibrationError(f"{path}{f':{mark.line + 1}' if mark else ''}: not valid YAML ({problem})") from None
    return camera_from_dict(document, path, text)


def format_project(camera: CameraModel, suffix: str) -> str:
    document = json.loads(json.dumps(camera.to_dict()))     # plain floats: numpy scalars are not YAML-safe
    if suffix == ".json":
        return json.dumps(document, indent=2) + "\n"
    return yaml.safe_dump(document, sort_keys=False)
