"""Camera models: one module each, all sharing the interface of ``base.CameraModel``."""
from calibkit.models.base import CameraModel
from calibkit.models.double_sphere import DoubleSphere
from calibkit.models.eucm import EUCM
from calibkit.models.kannala_brandt import KannalaBrandt
from calibkit.models.mei import MEI
from calibkit.models.ocam import OCam
from calibkit.models.pinhole import Pinhole

MODELS = {cls.model: cls for cls in (MEI, OCam, KannalaBrandt, DoubleSphere, EUCM, Pinhole)}

__all__ = ["CameraModel", "MEI", "OCam", "KannalaBrandt", "DoubleSphere", "EUCM", "Pinhole", "MODELS"]
