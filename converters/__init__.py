"""converters: the KITTI-360, Dur360BEV and Fisheye3DOD converters into one nuScenes-format store, their
synthetic replicas and MMDetection3D info files (the API is :mod:`converters.api`)."""
from calibkit.cli_support import toolkit_version as _toolkit_version
from converters.api import ConversionResult, convert, synthesize, validate_store, write_infos

__all__ = ["ConversionResult", "convert", "synthesize", "validate_store", "write_infos"]

__version__ = _toolkit_version()
