"""Tests of the least-squares solves of the motion-field equations (velnet.ego_solve)."""

import numpy as np
import torch

from data_tools.camera import Camera
from velnet.ego_solve import (
    doubled,
    ego_from_dense,
    grid_coords,
    photometric_sign,
    posterior_axes,
    solve_ego_motion,
    solve_lifted,
    solve_map,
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


def _exact_field(cam, depth, vw, exposure, h=16, w=16):
    """The exact field (1, 2, h, w) px over the exposure of velocities vw (6,) m/s, rad/s at depths (h, w) m."""
    x, y = grid_coords(h, w, 64, 64, cam.focal_px)
    u, v = x.numpy() * cam.focal_px + 32, y.numpy() * cam.focal_px + 32
    du, dv = cam.motion_field_px_per_s(u, v, depth, vw[:3], vw[3:])
    return torch.tensor(np.stack([du, dv])[None] * exposure, dtype=torch.float32)


PRIOR_MEAN = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
PRIOR_COV = torch.diag(torch.tensor([0.3, 0.3, 1.3, 1.0, 1.0, 1.0]) ** 2)


def test_a_still_frame_gets_the_prior_on_every_axis():
    cam = Camera.from_fov(64, 64)
    depth = torch.full((1, 1, 16, 16), 5.0)
    mean, cov = solve_map(torch.zeros(1, 2, 16, 16), depth, torch.tensor([0.0]), cam.focal_px, 64, 64,
                          PRIOR_MEAN, PRIOR_COV, 0.25)
    torch.testing.assert_close(mean[0], PRIOR_MEAN)
    torch.testing.assert_close(cov[0], PRIOR_COV)
    value, sd, observable = posterior_axes(mean, cov, PRIOR_MEAN, PRIOR_COV)
    assert not observable.any()
    torch.testing.assert_close(sd[0], PRIOR_COV.diagonal().sqrt())


def test_an_exact_field_recovers_a_known_velocity_with_a_narrow_interval():
    cam = Camera.from_fov(64, 64)
    depth = np.random.default_rng(0).uniform(2.0, 40.0, (16, 16))
    truth = np.array([0.4, -0.2, 1.5, 0.8, -1.1, 0.5])
    field = _exact_field(cam, depth, truth, 0.02)
    mean, cov = solve_map(field, torch.tensor(depth[None, None], dtype=torch.float32), torch.tensor([0.02]),
                          cam.focal_px, 64, 64, PRIOR_MEAN, PRIOR_COV, 1e-4)
    value, sd, observable = posterior_axes(mean, cov, PRIOR_MEAN, PRIOR_COV)
    assert observable.all()
    np.testing.assert_allclose(value[0].numpy(), truth, atol=5e-3)
    assert (sd[0] < 0.05 * PRIOR_COV.diagonal().sqrt()).all()  # a 0.01 px field: about 0.01 m/s, 0.1 deg/s


def test_translation_at_the_horizon_is_not_observable_and_returns_the_prior():
    # Every point 3 km away: the field is the rotation's alone, so translation keeps the prior and rotation is read.
    cam = Camera.from_fov(64, 64)
    depth = np.full((16, 16), 3000.0)
    truth = np.array([0.2, 0.1, 2.0, 0.8, -1.1, 0.5])
    field = _exact_field(cam, depth, truth, 0.02)
    mean, cov = solve_map(field, torch.tensor(depth[None, None], dtype=torch.float32), torch.tensor([0.02]),
                          cam.focal_px, 64, 64, PRIOR_MEAN, PRIOR_COV, 0.01)
    value, sd, observable = posterior_axes(mean, cov, PRIOR_MEAN, PRIOR_COV)
    assert observable[0].tolist() == [False, False, False, True, True, True]
    torch.testing.assert_close(value[0, :3], PRIOR_MEAN[:3])
    np.testing.assert_allclose(value[0, 3:].numpy(), truth[3:], atol=0.02)


def test_the_posterior_intervals_cover_as_stated_where_the_prior_is_true():
    # Velocities drawn from the prior and fields with noise of the stated variance: 90 % intervals of the posterior
    # cover 90 % of the draws on every axis (a Bayesian posterior's coverage under its own model is exact).
    cam = Camera.from_fov(64, 64)
    rng = np.random.default_rng(1)
    n = 400
    depth = rng.uniform(2.0, 40.0, (n, 16, 16))
    truth = rng.multivariate_normal(PRIOR_MEAN.numpy(), PRIOR_COV.numpy(), n)
    var = 0.5  # px^2: a field about as noisy as the prior is wide on the lateral axes
    fields = torch.cat([_exact_field(cam, d, t, 0.005) for d, t in zip(depth, truth)])
    fields = fields + var ** 0.5 * torch.tensor(rng.standard_normal(fields.shape), dtype=torch.float32)
    mean, cov = solve_map(fields, torch.tensor(depth[:, None], dtype=torch.float32), torch.full((n,), 0.005),
                          cam.focal_px, 64, 64, PRIOR_MEAN, PRIOR_COV, var)
    z = (mean.double().numpy() - truth) / cov.diagonal(dim1=1, dim2=2).sqrt().double().numpy()
    cover = (np.abs(z) <= 1.6449).mean(axis=0)
    assert np.all(np.abs(cover - 0.9) <= 0.045), cover  # 3 binomial standard errors at n = 400
    sd_ratio = cov.diagonal(dim1=1, dim2=2).sqrt().mean(dim=0) / PRIOR_COV.diagonal().sqrt()
    assert (sd_ratio < 1).all() and (sd_ratio[3:] < 0.5).all()  # the frame narrows every axis, rotation most


def test_a_field_of_either_sign_takes_the_sign_the_prior_favours():
    # A global shutter's field is the frame's up to one sign: negated, an exact field still solves to the velocity
    # that agrees with a prior whose mean lies on its side (a car driving forwards), and as given under a zero mean.
    cam = Camera.from_fov(64, 64)
    depth = np.random.default_rng(2).uniform(2.0, 40.0, (16, 16))
    truth = np.array([0.1, 0.0, 1.2, 0.3, -0.2, 0.1])
    field = _exact_field(cam, depth, truth, 0.02)
    d = torch.tensor(depth[None, None], dtype=torch.float32)
    e = torch.tensor([0.02])
    for f in (field, -field):
        mean, _ = solve_map(f, d, e, cam.focal_px, 64, 64, PRIOR_MEAN, PRIOR_COV, 1e-4, either_sign=True)
        np.testing.assert_allclose(mean[0].numpy(), truth, atol=5e-3)
    mean, _ = solve_map(-field, d, e, cam.focal_px, 64, 64, torch.zeros(6), PRIOR_COV, 1e-4, either_sign=True)
    np.testing.assert_allclose(mean[0].numpy(), -truth, atol=5e-3)
    signed, _ = solve_map(-field, d, e, cam.focal_px, 64, 64, PRIOR_MEAN, PRIOR_COV, 1e-4)
    np.testing.assert_allclose(signed[0].numpy(), -truth, atol=0.05)  # signed: the field as given


def test_the_sign_mixture_is_the_sure_sign_where_the_frame_tells_it_and_the_prior_where_it_cannot():
    cam = Camera.from_fov(64, 64)
    depth = np.random.default_rng(3).uniform(2.0, 40.0, (16, 16))
    truth = np.array([0.1, 0.0, 1.2, 0.3, -0.2, 0.1])
    field = _exact_field(cam, depth, truth, 0.02)
    d, e = torch.tensor(depth[None, None], dtype=torch.float32), torch.tensor([0.02])
    # The field itself fits either sign equally: the sign's evidence is the prior's, 2 theta' P^-1 mu for an exact
    # field, here a walker's forward speed known to 0.1 m/s: 2 x 1.2 x 1.2 / 0.01 = 288, beyond any doubt.
    walker = torch.diag(torch.tensor([0.3, 0.3, 0.1, 1.0, 1.0, 1.0]) ** 2)
    args = (d, e, cam.focal_px, 64, 64, PRIOR_MEAN * 1.2, walker, 1e-4)
    sure, sure_cov = solve_map(-field, *args, either_sign=True)
    mixed, mixed_cov = solve_map(-field, *args, either_sign=True, sign_temperature=1.0)
    np.testing.assert_allclose(sure[0].numpy(), truth, atol=5e-3)
    torch.testing.assert_close(mixed, sure)  # one sign, its own covariance
    torch.testing.assert_close(mixed_cov, sure_cov)
    # At a temperature far above the evidence it counts for nothing: both signs at half weight, the mean between
    # them (the prior's pull alone), the covariance widened by their spread, most on the axes the sign moves most.
    blind, blind_cov = solve_map(-field, *args, either_sign=True, sign_temperature=1e12)
    other, _ = solve_map(-field, *args)  # the other sign's posterior: the field as given
    torch.testing.assert_close(blind, (sure + other) / 2)
    spread = (sure - other)[0] / 2
    torch.testing.assert_close(blind_cov[0], sure_cov[0] + torch.outer(spread, spread), atol=1e-5, rtol=1e-4)
    assert (blind_cov[0].diagonal()[3:] > 10 * sure_cov[0].diagonal()[3:]).all()
