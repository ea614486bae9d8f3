"""Tests of the motion-field network and its least-squares ego-motion solve (velnet.motion_field)."""

import numpy as np
import pytest
import torch

from data_tools.camera import Camera
from velnet.config import ModelConfig
from velnet.motion_field import (
    MotionFieldNet,
    align_sign,
    grid_coords,
    sign_invariant_field_loss,
    solve_ego_motion,
)


@pytest.mark.parametrize("width", [0.125, 0.25])
def test_shapes_no_nan_and_every_parameter_gets_a_gradient(width):
    torch.manual_seed(0)
    net = MotionFieldNet(ModelConfig(width=width))
    x = torch.rand(2, 3, 64, 64)
    field, log_depth = net(x)
    assert field.shape == (2, 2, 16, 16) and log_depth.shape == (2, 1, 16, 16)
    assert torch.isfinite(field).all() and torch.isfinite(log_depth).all()
    vw = solve_ego_motion(field, log_depth.exp(), torch.full((2,), 0.02), 38.0, 64, 64)
    assert vw.shape == (2, 6) and torch.isfinite(vw).all()
    (vw.pow(2).sum() + field.abs().mean() + log_depth.abs().mean()).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing


def test_the_solve_recovers_a_known_velocity_from_an_exact_field():
    cam = Camera.from_fov(64, 64)
    h = w = 16
    x, y = grid_coords(h, w, 64, 64, cam.focal_px)
    u, v = x.numpy() * cam.focal_px + 32, y.numpy() * cam.focal_px + 32
    rng = np.random.default_rng(0)
    depth = rng.uniform(2.0, 40.0, (h, w))
    v_mps, w_rps = np.array([0.4, -0.2, 1.5]), np.array([0.8, -1.1, 0.5])
    du, dv = cam.motion_field_px_per_s(u, v, depth, v_mps, w_rps)
    exposure = 0.02
    field = torch.tensor(np.stack([du, dv])[None] * exposure, dtype=torch.float32)
    got = solve_ego_motion(field, torch.tensor(depth[None, None], dtype=torch.float32), torch.tensor([exposure]),
                           cam.focal_px, 64, 64)[0].double().numpy()
    np.testing.assert_allclose(got, np.concatenate([v_mps, w_rps]), atol=2e-3)


def test_a_zero_weight_leaves_a_pixel_out_of_the_solve():
    cam = Camera.from_fov(64, 64)
    x, y = grid_coords(8, 8, 64, 64, cam.focal_px)
    du, dv = cam.motion_field_px_per_s(x.numpy() * cam.focal_px + 32, y.numpy() * cam.focal_px + 32,
                                       np.full((8, 8), 5.0), [0.0, 0.0, 2.0], [0.0, 0.3, 0.0])
    field = torch.tensor(np.stack([du, dv])[None] * 0.01, dtype=torch.float32)
    weight = torch.ones(1, 1, 8, 8)
    field[0, :, 0, 0] += 50.0  # a wild pixel
    weight[0, 0, 0, 0] = 0.0
    got = solve_ego_motion(field, torch.full((1, 1, 8, 8), 5.0), torch.tensor([0.01]), cam.focal_px, 64, 64, weight)
    np.testing.assert_allclose(got[0].numpy(), [0, 0, 2.0, 0, 0.3, 0], atol=2e-3)


def test_field_loss_and_scoring_are_sign_invariant():
    f = torch.randn(3, 2, 4, 4)
    assert sign_invariant_field_loss(-f, f) == 0 and sign_invariant_field_loss(f, f) == 0
    assert sign_invariant_field_loss(torch.zeros_like(f), f) > 0
    t = torch.randn(3, 6)
    assert torch.equal(align_sign(-t, t), t) and torch.equal(align_sign(t, t), t)
