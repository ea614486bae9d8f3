"""The camera's geometry: the flat ground's depth and the motion field of an ego-motion."""

from data_tools.camera import Camera


def test_ground_depth_and_motion_field_match_the_renderer_trajectory():
    """A ground pixel's depth lands on the renderer's ground; its image motion is the motion field of the labels."""
    import math

    import numpy as np

    from data_tools.presets import preset_config
    from data_tools.render import T0_S, render_frame, sequence_context

    cfg = preset_config("drone", {"width": 64, "height": 48, "n_sequences": 2, "frames_per_sequence": 2, "seed": 3,
                                  "attitude_from_speed": False})
    ctx = sequence_context(cfg, 1)
    _, row = render_frame(cfg, ctx, 1)
    t, dt = T0_S + 1 / cfg.frame_rate_hz, 1e-3
    (R, p), (R2, p2) = ctx.trajectory.pose(t), ctx.trajectory.pose(t + dt)
    up = R.T @ np.array([0.0, 1.0, 0.0])  # the world's up in the camera frame
    cam = Camera.from_render_config(cfg)
    cam = Camera(cam.width_px, cam.height_px, cam.focal_px, height_m=float(p[1]),
                 pitch_deg=math.degrees(math.asin(float(-up[2]))))
    assert abs(up[0]) < 0.05  # the drone flies nearly unrolled: the flat-ground formula's assumption
    u, v = np.array([20.0, 40.0, 32.0]), np.array([40.0, 44.0, 36.0])
    Z = cam.ground_depth_m(u, v)
    Xc = np.stack([(u - 32) / cam.focal_px * Z, (v - 24) / cam.focal_px * Z, Z], axis=1)
    Xw = Xc @ R.T + p
    np.testing.assert_allclose(Xw[:, 1], 0.0, atol=0.05 * float(p[1]))
    moved = cam.project((Xw - p2) @ R2)
    w = np.radians([row["wx_dps"], row["wy_dps"], row["wz_dps"]])
    du, dv = cam.motion_field_px_per_s(u, v, Z, [row["vx_mps"], row["vy_mps"], row["vz_mps"]], w)
    np.testing.assert_allclose((moved[:, 0] - u) / dt, du, rtol=0.1, atol=0.5)
    np.testing.assert_allclose((moved[:, 1] - v) / dt, dv, rtol=0.1, atol=0.5)
