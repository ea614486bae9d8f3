"""Tests of the least-squares solves of the motion-field equations (velnet.ego_solve)."""

import numpy as np
import torch

from data_tools.camera import Camera
from velnet.ego_solve import (
    doubled,
    ego_from_dense,
    grid_coords,
    photometric_sign,
    solve_ego_motion,
    solve_lifted,
)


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


def test_the_solve_recovers_the_frame_time_velocity_through_a_rolling_shutter():
    # Each grid row r is exposed about t_r and shows the motion then, (v, w) a cubic in time, at the place its
    # (frame-time) point had moved to by t_r: a field built so, exactly, by iterating that place to its fixed point.
    cam = Camera.from_fov(64, 64)
    h = w = 16
    readout = 0.09
    x, y = grid_coords(h, w, 64, 64, cam.focal_px)
    u0, v0 = x.numpy() * cam.focal_px + 32, y.numpy() * cam.focal_px + 32
    t_r = np.repeat(((np.arange(h) + 0.5) / h - 0.5)[:, None] * readout, w, axis=1)
    depth = np.random.default_rng(1).uniform(2.0, 40.0, (h, w))
    coef = np.array([[0.4, -0.2, 1.5, 0.8, -1.1, 0.5], [3.0, 1.0, -2.0, 20.0, -15.0, 9.0],
                     [-10.0, 5.0, 0.0, 150.0, 90.0, -60.0], [0.0, 30.0, 0.0, -900.0, 400.0, 700.0]])
    vw = sum(coef[k][:, None, None] * t_r[None] ** k for k in range(4))  # (6, h, w) at each row's time
    u, v = u0.copy(), v0.copy()
    for _ in range(30):
        du, dv = cam.motion_field_px_per_s(u, v, depth, vw[:3], vw[3:])
        u, v = u0 + du * t_r, v0 + dv * t_r
    exposure = 0.02
    field = torch.tensor(np.stack([du, dv])[None] * exposure, dtype=torch.float32)
    args = (field, torch.tensor(depth[None, None], dtype=torch.float32), torch.tensor([exposure]), cam.focal_px, 64, 64)
    got = solve_ego_motion(*args, readout_s=readout)[0].double().numpy()
    np.testing.assert_allclose(got, coef[0], atol=5e-3)
    assert np.abs(solve_ego_motion(*args)[0].double().numpy() - coef[0]).max() > 0.1  # the global solve cannot


def test_the_lifted_solve_recovers_a_velocity_up_to_sign_from_the_fields_lines():
    # Through a global shutter only the field's lines (its doubled-angle form) are in the frame: the lifted solve
    # gives (v, w) up to one global sign, and the signed re-solve after it the same as from the signed field.
    cam = Camera.from_fov(64, 64)
    x, y = grid_coords(16, 16, 64, 64, cam.focal_px)
    depth = np.random.default_rng(3).uniform(2.0, 40.0, (16, 16))
    truth = np.array([0.4, -0.2, 1.5, 0.8, -1.1, 0.5])
    du, dv = cam.motion_field_px_per_s(x.numpy() * cam.focal_px + 32, y.numpy() * cam.focal_px + 32, depth,
                                       truth[:3], truth[3:])
    field = torch.tensor(np.stack([du, dv])[None] * 0.02, dtype=torch.float32)
    g, z = doubled(field), torch.tensor(depth[None, None], dtype=torch.float32)
    got = solve_lifted(g, z, torch.tensor([0.02]), cam.focal_px, 64, 64)[0].double().numpy()
    assert min(np.abs(got - truth).max(), np.abs(got + truth).max()) < 5e-3
    full = ego_from_dense(g, z.log(), torch.tensor([0.02]), cam.focal_px, 64, 64, lifted=True)[0].double().numpy()
    want = np.concatenate([truth[:3], np.degrees(truth[3:])])
    assert min(np.abs(full - want).max(), np.abs(full + want).max()) < 5e-2
    # A frame that does not move gives a short answer, never a long one (the floor of the eigenvalue).
    still = solve_lifted(torch.zeros_like(g), z, torch.tensor([0.02]), cam.focal_px, 64, 64)
    assert torch.isfinite(still).all() and still.abs().max() < 1e-3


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


def test_the_previous_frame_tells_the_sign_of_the_motion():
    prev = torch.nn.functional.avg_pool2d(torch.rand(1, 3, 40, 40), 3, 1, 1)  # a smooth random texture
    cur = torch.roll(prev, shifts=3, dims=-1)  # every point 3 px to the right a frame later
    flow = torch.zeros(1, 2, 40, 40)
    flow[:, 0] = 3.0
    assert photometric_sign(cur, prev, flow) == 1 and photometric_sign(cur, prev, -flow) == -1
    assert photometric_sign(cur, prev, torch.zeros_like(flow)) == 0  # no motion: nothing to tell
