"""Polar -> Cartesian warp against an analytic field, with and without the circular seam padding."""
import math

import torch
import torch.nn.functional as F

from fusion.geometry.grids import CartesianGrid, PolarGrid
from fusion.models.warp import PolarToCartesian

POLAR = PolarGrid(0.0, 24.0, 30, 128)
CARTESIAN = CartesianGrid(-16.0, 16.0, -16.0, 16.0, 0.5, 0.5)


def field(rho, phi):
    """Smooth and 2*pi-periodic in phi, so continuous across the seam."""
    return 1.5 - torch.cos(phi) + 0.5 * torch.sin(2 * phi) + rho / 20


def sampled_polar():
    rho, phi = POLAR.cell_centres(dtype=torch.float64)
    return field(rho, phi)[None, None]


def cartesian_truth():
    x, y = CARTESIAN.cell_centres(dtype=torch.float64)
    return field(torch.hypot(x, y), torch.atan2(y, x)), torch.hypot(x, y), torch.atan2(y, x)


def test_warp_matches_analytic_field_across_the_seam():
    warped = PolarToCartesian(POLAR, CARTESIAN).double()(sampled_polar())[0, 0]
    truth, rho, phi = cartesian_truth()
    far = rho > 5
    seam = far & (phi.abs() > math.pi - 2 * POLAR.d_phi)
    assert seam.sum() > 10
    error = (warped - truth).abs()
    assert error[far].max() < 0.01
    assert error[seam].max() < 0.01


def test_seam_breaks_without_circular_padding():
    """The same bilinear sampling without the wrap-around column: the seam is wrong, so the padding is needed."""
    module = PolarToCartesian(POLAR, CARTESIAN).double()
    grid = module.sampling_grid.double()
    # undo the padded normalisation: column c counted from the padded edge -> unpadded tensor
    column = (grid[..., 0] + 1) / 2 * (POLAR.n_phi + 2) - 1
    unpadded = torch.stack([2 * column / POLAR.n_phi - 1, grid[..., 1]], -1)
    warped = F.grid_sample(sampled_polar(), unpadded[None], align_corners=False)[0, 0]
    truth, rho, phi = cartesian_truth()
    seam = (rho > 5) & (phi.abs() > math.pi - 0.5 * POLAR.d_phi)  # beyond the last column centre
    assert seam.sum() > 4
    assert (warped - truth).abs()[seam].max() > 0.2


def test_outside_outer_ring_is_zero_and_shape():
    polar = PolarGrid(0.0, 8.0, 10, 32)
    out = PolarToCartesian(polar, CARTESIAN)(torch.ones(2, 3, 10, 32))
    assert out.shape == (2, 3, *CARTESIAN.shape)
    _, rho, _ = cartesian_truth()
    assert (out[:, :, rho > 8.0 + polar.d_rho] == 0).all()
    assert torch.allclose(out[:, :, (rho > 1) & (rho < 7)], torch.ones(()))


def test_warp_gradcheck():
    polar = PolarGrid(0.0, 4.0, 4, 8)
    module = PolarToCartesian(polar, CartesianGrid(-3.0, 3.0, -3.0, 3.0, 1.0, 1.0)).double()
    features = torch.randn(1, 2, 4, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(module, (features,))
