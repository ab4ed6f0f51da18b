"""convert-model: refits recover closed-form equivalences between models."""
from __future__ import annotations

import numpy as np
import pytest

from calibkit import EUCM, MEI, DoubleSphere, KannalaBrandt, OCam
from calibkit.convert import convert_model


def test_undistorted_mei_is_the_eucm_with_beta_one():
    """UCM equivalence: alpha = xi / (1 + xi), f = gamma / (1 + xi) (Usenko et al. 2018)."""
    mei = MEI(1.4, 0.0, 0.0, 0.0, 0.0, 820.0, 815.0, 650.0, 470.0, 1280, 960, tangential=False)
    eucm, report = convert_model(mei, "eucm")
    np.testing.assert_allclose([eucm.alpha, eucm.beta, eucm.fx, eucm.fy, eucm.cx, eucm.cy],
                               [1.4 / 2.4, 1.0, 820 / 2.4, 815 / 2.4, 650.0, 470.0], rtol=1e-6)
    assert report.rms_px < 1e-6 and report.max_incidence_deg > 95


def test_double_sphere_with_xi_zero_is_the_same_ucm():
    eucm = EUCM(300.0, 300.0, 640.0, 480.0, 0.55, 1.0, 1280, 960)
    ds, report = convert_model(eucm, "ds")
    assert abs(ds.xi) < 1e-5 and abs(ds.alpha - 0.55) < 1e-6 and report.max_px < 1e-4


def test_equidistant_ocam_becomes_an_undistorted_kannala_brandt():
    ocam = OCam.equidistant(800, 800, 170.0, order=8)
    kb, report = convert_model(ocam, "kb")
    focal = 400 / np.radians(85)
    np.testing.assert_allclose([kb.fx, kb.fy], [focal, focal], rtol=1e-4)
    assert max(abs(kb.k1), abs(kb.k2), abs(kb.k3), abs(kb.k4)) < 1e-3
    assert report.rms_px < 0.01


def test_ocam_refit_of_a_double_sphere_lens_beyond_90_degrees():
    ds = DoubleSphere(350.0, 350.0, 640.0, 480.0, -0.2, 0.6, 1280, 960)
    ocam, report = convert_model(ds, "ocam", order=8, fov_deg=200)
    assert report.max_incidence_deg > 99
    assert report.rms_px < 0.1 and report.max_angle_deg < 0.1, report.summary()
    assert len(ocam.invpol) > 2


def test_unknown_target_is_refused():
    with pytest.raises(ValueError, match="unknown target"):
        convert_model(KannalaBrandt(300.0, 300.0, 640.0, 480.0, 0, 0, 0, 0, 1280, 960), "spherical")
