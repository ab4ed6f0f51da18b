"""calibkit: fisheye camera models, ray tables and calibration for the GA-HF toolkit.

Camera frame: x right, y down, z forward; pixel (u, v) = (column, row) with integer pixel centres.
"""
from calibkit.errors import CalibrationError
from calibkit.fit.api import fit_mei, fit_ocam
from calibkit.io import camera_from_dict, load_camera, save_camera
from calibkit.models import EUCM, MEI, MODELS, CameraModel, DoubleSphere, KannalaBrandt, OCam, Pinhole
from calibkit.raytable import RayTable, ray_table
from calibkit.rig import RigCamera, default_rig

__all__ = ["CalibrationError", "CameraModel", "MEI", "OCam", "KannalaBrandt", "DoubleSphere", "EUCM", "Pinhole",
           "MODELS", "load_camera", "save_camera", "camera_from_dict", "ray_table", "RayTable", "default_rig",
           "RigCamera", "fit_ocam", "fit_mei"]

from calibkit.cli_support import toolkit_version as _toolkit_version

__version__ = _toolkit_version()
