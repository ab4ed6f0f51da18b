"""GA-HF fusion detector, its baselines and ablations in pure PyTorch.

Frame conventions (stated once, in :mod:`fusion.geometry.grids`): the ego frame is x forward, y left, z up; Cartesian
BEV tensors are ``[B, C, ny, nx]`` (rows = y, columns = x); polar BEV tensors are ``[B, C, Nrho, Nphi]`` (rows =
radius, columns = azimuth, phi = atan2(y, x) in [-pi, pi)).
"""

from calibkit.cli_support import toolkit_version as _toolkit_version
from fusion.api import Predictions, TrainResult, detector_config, predict, train

__all__ = ["Predictions", "TrainResult", "detector_config", "predict", "train"]

__version__ = _toolkit_version()
