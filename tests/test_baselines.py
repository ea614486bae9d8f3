"""Classical blur estimation and two-frame optical flow: accuracy on real photographs and CLIs."""

import json

import cv2
import numpy as np
import pytest
from PIL import Image
from skimage import data

from data_tools.camera import Camera
from data_tools.presets import preset_config
from data_tools.psf import convolve_image, linear_motion_psf
from data_tools.render import render_frame, sequence_context
from velnet.baselines.blur import estimate_linear_blur, fit_depth_constant, physics_speed_mps
from velnet.baselines.flow import EgoMotion, dense_flow, ego_flow, fit_ego_motion
from velnet.cli import main
from velnet.probes import angle_error_deg


def test_blur_estimate_on_real_photos():
    rng = np.random.default_rng(0)
    a_err, l_rel = [], []
    for name in ("camera", "astronaut"):
        img = getattr(data, name)().astype(np.float64)
        for L in (9, 17, 31, 45, 55):
            for ang in (0, 25, 70, 90, 135, 160):
                b = np.clip(convolve_image(img, linear_motion_psf(L, ang)) + rng.normal(0, 1, img.shape), 0, 255)
                e = estimate_linear_blur(b)
                a_err.append(angle_error_deg(e.angle_deg, ang))
                l_rel.append(abs(e.length_px - L) / L)
    # Targets of published classical estimators on real photos: ~4.7 deg angle MAE, ~5 % length error.
    assert np.mean(a_err) < 4.7, np.mean(a_err)
    # Length: the typical error is within target; rare gross failures (a trough at a wrong radius) are counted.
    l_rel = np.array(l_rel)
    assert np.median(l_rel) < 0.05 and (l_rel < 0.10).mean() >= 0.9, (np.median(l_rel), (l_rel < 0.10).mean())


def test_physics_speed_round_trip():
    f, e, depth = 38.0, 0.02, 6.0
    speeds = np.array([3.0, 7.0, 12.0])
    lengths = speeds * e * f / depth
    assert fit_depth_constant(lengths, speeds, f, np.full(3, e)) == pytest.approx(depth)
    assert physics_speed_mps(lengths[1], depth, f, e) == pytest.approx(7.0)
    assert np.isnan(physics_speed_mps(3.0, depth, f, 0.0))


def test_ego_motion_fit_on_constructed_flow():
    truth = EgoMotion(tx=1.5, ty=-0.7, rotation=0.01, scale=0.03, residual_px=np.zeros((1, 1)))
    flow = ego_flow(truth, (96, 128))
    flow[10:22, 10:22] += (6.0, 0.0)  # an independently moving object
    em = fit_ego_motion(flow, grid=8)
    assert em.tx == pytest.approx(1.5, abs=0.15) and em.ty == pytest.approx(-0.7, abs=0.15)
    assert em.rotation == pytest.approx(0.01, abs=2e-3) and em.scale == pytest.approx(0.03, abs=2e-3)
    i, j = np.unravel_index(np.argmax(em.residual_px), em.residual_px.shape)
    assert (i, j) == (1, 1) or (i, j) == (0, 0) or (i, j) == (1, 0) or (i, j) == (0, 1)


@pytest.mark.parametrize("shift, angle_deg, scale", [((3.0, -2.0), 0.0, 1.0), ((0.0, 0.0), 2.0, 1.0),
                                                     ((0.0, 0.0), 0.0, 1.03), ((1.5, 1.0), 1.0, 1.02)])
def test_ego_motion_from_opencv_flow_on_a_photo(shift, angle_deg, scale):
    img = cv2.resize(data.astronaut(), (256, 256), interpolation=cv2.INTER_AREA)
    h, w = img.shape[:2]
    # Similarity about the image centre (cv2 angles are counter-clockwise in a y-down image).
    M = cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, scale)
    M[:, 2] += shift
    moved = cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    em = fit_ego_motion(dense_flow(img, moved), grid=8)
    assert em.tx == pytest.approx(shift[0], abs=0.35) and em.ty == pytest.approx(shift[1], abs=0.35)
    # Image y points down, so a counter-clockwise turn on screen is a negative rotation in the fit's frame.
    assert em.rotation == pytest.approx(-np.radians(angle_deg) * scale, abs=0.004)
    assert em.scale == pytest.approx(scale * np.cos(np.radians(angle_deg)) - 1, abs=0.004)


def test_estimate_blur_cli(tmp_path, capsys):
    img = data.camera().astype(np.float64)
    Image.fromarray(np.clip(convolve_image(img, linear_motion_psf(21, 40)), 0, 255).astype(np.uint8)).save(
        p := tmp_path / "blurred.png")
    assert main(["estimate-blur", str(p), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert angle_error_deg(out["angle_deg"], 40) < 3 and abs(out["length_px"] - 21) < 2 and out["confidence"] > 0
    (tmp_path / "bad.png").write_bytes(b"nope")
    assert main(["estimate-blur", str(tmp_path / "bad.png")]) == 2
    assert main(["estimate-blur", str(tmp_path / "missing.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("velnet: error:") for e in err)


def test_flow_speed_cli_on_rendered_frames(tmp_path, capsys):
    # Two consecutive 128 px frames of slow campus sequences: metric speed with no other input.
    cfg = preset_config("sharp", {"width": 128, "height": 128, "n_sequences": 4, "frames_per_sequence": 2,
                                  "scene_classes": ("campus",), "seed": 0})
    rel = []
    for s in range(4):
        ctx = sequence_context(cfg, s)
        (a, row), (b, _) = render_frame(cfg, ctx, 0), render_frame(cfg, ctx, 1)
        Image.fromarray(a).save(p1 := tmp_path / f"s{s}_f0.png")
        Image.fromarray(b).save(p2 := tmp_path / f"s{s}_f1.png")
        assert main(["flow-speed", str(p1), str(p2), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        rel.append(abs(out["speed_mps"] - row["speed_mps"]) / row["speed_mps"])
    assert np.median(rel) < 0.1, rel
    Image.fromarray(a[:64]).save(p3 := tmp_path / "half.png")
    assert main(["flow-speed", str(p1), str(p3)]) == 2
    assert main(["flow-speed", str(p1), str(tmp_path / "none.png")]) == 2
    assert main(["flow-speed", str(p1), str(p2), "--dt", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "differ in size" in err[0]


def _ground_view(texture, width, height, focal_px, height_m, pitch_deg, z_m, px_per_m=50.0, ss=3, heading_rad=0.0,
                 x_m=0.0):
    """A camera's view of a textured ground plane (sky grey above) at ground position (x_m, z_m), heading turned
    heading_rad to the right of +z, ss x ss supersampled.

    The texture tiles every 512 / px_per_m = 10 m, beyond the largest travel the tests use.
    """
    if ss > 1:
        big = _ground_view(texture, width * ss, height * ss, focal_px * ss, height_m, pitch_deg, z_m, px_per_m, 1,
                           heading_rad, x_m)
        return big.reshape(height, ss, width, ss).mean(axis=(1, 3))
    from velnet.baselines.ground_vo import ground_normal

    n = ground_normal(pitch_deg)
    p = np.radians(pitch_deg)
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    rays = np.stack([(xs - width / 2) / focal_px, (ys - height / 2) / focal_px, np.ones_like(xs)], axis=-1)
    down = rays @ n
    t = np.where(down > 1e-6, height_m / np.where(down > 1e-6, down, 1), np.nan)
    X = rays * t[..., None]  # camera frame
    fwd = X[..., 1] * -np.sin(p) + X[..., 2] * np.cos(p)  # metres ahead along the ground
    c, s = np.cos(heading_rad), np.sin(heading_rad)  # the heading's forward is (s, c) in ground (x, z), right (c, -s)
    u = np.nan_to_num(((X[..., 0] * c + fwd * s + x_m) * px_per_m) % texture.shape[1])
    v = np.nan_to_num(((-X[..., 0] * s + fwd * c + z_m) * px_per_m) % texture.shape[0])
    from scipy import ndimage

    img = ndimage.map_coordinates(texture, [v, u], order=1, mode="wrap")
    return np.where(np.isfinite(t), img, 180.0).astype(np.float64)


@pytest.mark.parametrize("speed", [5.0, 15.0, 28.0])
def test_ground_plane_speed_on_constructed_motion(speed):
    from skimage import data

    from velnet.baselines.ground_vo import ground_plane_motion

    tex = data.gravel().astype(np.float64)
    f, h, pitch = 0.5 * 128 / np.tan(np.radians(40)), 1.65, 2.0
    a = _ground_view(tex, 128, 96, f, h, pitch, 10.0)
    b = _ground_view(tex, 128, 96, f, h, pitch, 10.0 + speed * 0.1)
    gm = ground_plane_motion(a, b, Camera(128, 96, f, h, pitch, frame_interval_s=0.1))
    assert gm.speed_mps == pytest.approx(speed, rel=0.1) and gm.reason is None


def test_ground_homography_moves_ground_points():
    from velnet.baselines.ground_vo import ground_homography, ground_normal

    K, pitch, h = Camera(128, 96, 76.3).matrix(), 3.0, 1.65
    n = ground_normal(pitch)
    p = np.radians(pitch)
    fwd = np.array([0, -np.sin(p), np.cos(p)])
    rng = np.random.default_rng(0)
    for _ in range(5):
        # A ground point in camera 1 (n.X = h), the camera moved 2.3 m forward and 0.4 m right, no turn.
        X1 = np.array([rng.uniform(-3, 3), 0.0, rng.uniform(4, 30)])
        X1[1] = (h - n[2] * X1[2]) / n[1]
        X2 = X1 - (2.3 * fwd + np.array([0.4, 0, 0]))
        H = ground_homography(K, n, h, 2.3, 0.4, 0.0, pitch)
        q = H @ (K @ X1 / X1[2])
        np.testing.assert_allclose(q[:2] / q[2], (K @ X2 / X2[2])[:2], atol=1e-9)


@pytest.mark.parametrize("case", ["blank", "no_ground"])
def test_unmeasurable_pairs_are_said_so(tmp_path, capsys, case):
    if case == "blank":
        a = b = np.full((96, 128, 3), 120, np.uint8)
    else:  # looking at the sky: the ground is out of view
        rng = np.random.default_rng(0)
        a = rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)
        b = np.roll(a, 2, axis=1)
    Image.fromarray(a).save(tmp_path / "a.png")
    Image.fromarray(b).save(tmp_path / "b.png")
    pitch = ["--pitch-deg", "-50"] if case == "no_ground" else []
    assert main(["flow-speed", str(tmp_path / "a.png"), str(tmp_path / "b.png"), *pitch]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be measured" in err[0]
    assert main(["flow-speed", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "--json", *pitch]) == 2
    out = json.loads(capsys.readouterr().out)
    assert out["speed_mps"] is None and out["reason"]


@pytest.mark.parametrize("flag", [["--dt", "nan"], ["--focal-px", "-3"], ["--pitch-deg", "inf"]])
def test_flow_speed_bad_numbers(tmp_path, capsys, flag):
    Image.fromarray(np.zeros((32, 32, 3), np.uint8)).save(tmp_path / "a.png")
    assert main(["flow-speed", str(tmp_path / "a.png"), str(tmp_path / "a.png"), *flag]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("velnet: error:")


def _blurred_ground_view(texture, width, height, focal_px, speed_mps, exposure_s, n_sub=24, yaw_rate_dps=0.0):
    """The ground view integrated over an exposure while the camera drives forward, turning right at yaw_rate_dps
    along the arc of that turn (n_sub instants, centred on heading 0 at z = 10 m)."""
    out = []
    for k in range(n_sub):
        t = exposure_s * ((k + 0.5) / n_sub - 0.5)
        psi = np.radians(yaw_rate_dps) * t
        # along the arc: x = (1 - cos psi) v / w, z = sin(psi) v / w, or a straight line without a turn
        x, z = ((1 - np.cos(psi)) * speed_mps / np.radians(yaw_rate_dps), np.sin(psi) * speed_mps / np.radians(
            yaw_rate_dps)) if yaw_rate_dps else (0.0, speed_mps * t)
        out.append(_ground_view(texture, width, height, focal_px, 1.65, 2.0, 10.0 + z, heading_rad=psi, x_m=x))
    return np.mean(out, axis=0)


@pytest.mark.parametrize("speed", [15.0, 28.0])
def test_ground_blur_speed_on_constructed_exposure(speed):
    from velnet.baselines.ground_blur import ground_blur_speed

    tex = data.gravel().astype(np.float64)
    f = 0.5 * 64 / np.tan(np.radians(40))
    img = _blurred_ground_view(tex, 64, 64, f, speed, 0.036)
    r = ground_blur_speed(img, Camera(64, 64, f, exposure_s=0.036))
    assert r.reason is None and r.speed_mps == pytest.approx(speed, rel=0.15)


def test_ground_blur_says_when_there_is_nothing_to_read():
    from velnet.baselines.ground_blur import ground_blur_speed

    tex = data.gravel().astype(np.float64)
    f = 0.5 * 64 / np.tan(np.radians(40))
    sharp = _ground_view(tex, 64, 64, f, 1.65, 2.0, 10.0)
    # The sharp twin of the 15 m/s test frame, read as if exposed for 36 ms: no trough, so no number.
    r = ground_blur_speed(sharp, Camera(64, 64, f, exposure_s=0.036))
    assert r.speed_mps is None and "no clear blur trough" in r.reason
    assert ground_blur_speed(sharp, Camera(64, 64, f, exposure_s=0.0)).reason.startswith("no exposure")
    flat = np.full((64, 64), 120.0)
    assert "no texture" in ground_blur_speed(flat, Camera(64, 64, f, exposure_s=0.036)).reason
    with pytest.raises(ValueError, match="too small"):
        ground_blur_speed(np.zeros((8, 8)), Camera(64, 64, f, exposure_s=0.036))


def test_ground_blur_paths_follow_the_homography():
    from velnet.baselines.ground_blur import blur_paths

    f = 0.5 * 64 / np.tan(np.radians(40))
    xs, ys = np.array([32.0, 10.0, 54.0]), np.array([60.0, 50.0, 45.0])
    c, u, length = blur_paths(Camera(64, 64, f, 1.65, 2.0), xs, ys, 0.5)
    # Forward motion smears ground pixels away from the focus of expansion, longer near the camera.
    assert np.all(u[1] > 0) and u[0, 0] == pytest.approx(0, abs=1e-9) and u[0, 1] < 0 < u[0, 2]
    assert length[0] > length[1] > 0 and length[0] > length[2]
    c2, _, length2 = blur_paths(Camera(64, 64, f, 1.65, 2.0), xs, ys, 1.0)
    assert np.all(length2 > 1.9 * length)


def test_ground_plane_reverse_search():
    from velnet.baselines.ground_vo import ground_plane_motion

    tex = data.gravel().astype(np.float64)
    f, h, pitch = 0.5 * 128 / np.tan(np.radians(40)), 1.65, 2.0
    a = _ground_view(tex, 128, 96, f, h, pitch, 10.0)
    b = _ground_view(tex, 128, 96, f, h, pitch, 9.0)  # 1 m backwards in 0.1 s
    back = ground_plane_motion(a, b, Camera(128, 96, f, h, pitch, frame_interval_s=0.1), reverse=True)
    assert back.forward_m == pytest.approx(-1.0, rel=0.1) and back.speed_mps == pytest.approx(10.0, rel=0.1)
    # The default (a vehicle camera) searches forward only and must not turn the reversal into a forward speed.
    fwd = ground_plane_motion(a, b, Camera(128, 96, f, h, pitch, frame_interval_s=0.1))
    assert fwd.speed_mps is None and "no clear alignment" in fwd.reason


def test_blur_speed_cli(tmp_path, capsys):
    tex = data.gravel().astype(np.float64)
    f = 0.5 * 64 / np.tan(np.radians(40))
    img = np.clip(_blurred_ground_view(tex, 64, 64, f, 15.0, 0.036), 0, 255).round().astype(np.uint8)
    Image.fromarray(img).save(tmp_path / "blurred.png")
    assert main(["blur-speed", str(tmp_path / "blurred.png"), "--exposure-s", "0.036", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["speed_mps"] == pytest.approx(15.0, rel=0.15) and out["reason"] is None and "yaw_rate_dps" not in out
    assert main(["blur-speed", str(tmp_path / "blurred.png"), "--exposure-s", "0.036", "--turn"]) == 0
    line = capsys.readouterr().out.split()
    assert line[0] == "speed_mps" and line[2] == "yaw_rate_dps" and float(line[3]) == 0.0  # a straight drive
    # Its sharp twin shows no blur: exit 2 and a null speed with the reason, never a number.
    sharp = np.clip(_ground_view(tex, 64, 64, f, 1.65, 2.0, 10.0), 0, 255).round().astype(np.uint8)
    Image.fromarray(sharp).save(tmp_path / "sharp.png")
    assert main(["blur-speed", str(tmp_path / "sharp.png"), "--exposure-s", "0.036", "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert out["speed_mps"] is None and "no clear blur trough" in out["reason"]
    assert main(["blur-speed", str(tmp_path / "sharp.png"), "--exposure-s", "0.036"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be read from its blur" in err[0]


def test_split_baselines_same_over_worker_processes(tiny_dataset):
    # Each frame's estimate depends on that frame alone: two spawned workers give the serial numbers
    # (to rounding: the workers' BLAS/OpenCV run on one thread, so sums may associate differently).
    from velnet.baselines.apply import flow_predictions, ground_blur_predictions
    from velnet.data import load_split

    te = load_split(tiny_dataset, "test", (48, 48))
    cam = Camera.from_fov(48, 48, frame_interval_s=0.1)
    one = flow_predictions(te, cam, workers=1)
    two = flow_predictions(te, cam, workers=2)
    assert np.isfinite(one).sum() > 0
    np.testing.assert_allclose(one, two, rtol=1e-12)
    np.testing.assert_allclose(ground_blur_predictions(te, cam, workers=1), ground_blur_predictions(te, cam, workers=2),
                               rtol=1e-12)
    from velnet.study.baselines import ego_motion_baselines

    rows = np.flatnonzero(te.labels.frame.to_numpy() == 0)
    ego = [ego_motion_baselines(te, cam.with_exposure(0.01), rows, workers=w) for w in (1, 2)]
    assert set(ego[0]) == {"two_frame_ground_plane_vo", "single_image_ground_blur"}
    for k, pred in ego[0].items():
        assert pred.shape == (len(te), 6) and np.isnan(np.delete(pred, rows, axis=0)).all()
        np.testing.assert_allclose(pred, ego[1][k], rtol=1e-12)
    assert np.isfinite(ego[0]["two_frame_ground_plane_vo"][rows]).any()


def test_turning_blur_paths_follow_the_motion_field():
    from velnet.baselines.ground_blur import blur_paths
    from velnet.study.baselines import ego_vectors

    cam = Camera(128, 96, 76.3, 1.65, 3.0)
    xs, ys = np.array([20.0, 64.0, 110.0, 40.0]), np.array([80.0, 90.0, 70.0, 60.0])
    exposure_s, speed_mps, yaw_dps = 0.004, 12.0, 30.0
    for yaw in (yaw_dps, -yaw_dps):
        _, u, length = blur_paths(cam, xs, ys, speed_mps * exposure_s, np.radians(yaw) * exposure_s)
        # The labels' convention: camera-frame velocity and rotation (the renderer's, tests/test_camera.py).
        e = ego_vectors(np.array([speed_mps]), np.array([0.0]), np.array([yaw]), cam.pitch_deg)[0]
        du, dv = cam.motion_field_px_per_s(xs, ys, cam.ground_depth_m(xs, ys), e[:3], np.radians(e[3:]))
        np.testing.assert_allclose(u * length, np.stack([du, dv]) * exposure_s, rtol=0.02, atol=0.01)


@pytest.mark.parametrize("yaw_dps", [-40.0, 0.0, 40.0])
def test_ground_blur_finds_the_turn(yaw_dps):
    from velnet.baselines.ground_blur import ground_blur_speed

    tex = data.gravel().astype(np.float64)
    f = 0.5 * 128 / np.tan(np.radians(40))
    img = _blurred_ground_view(tex, 128, 128, f, 15.0, 0.036, yaw_rate_dps=yaw_dps)
    r = ground_blur_speed(img, Camera(128, 128, f, exposure_s=0.036), search_yaw=True)
    assert r.reason is None and r.speed_mps == pytest.approx(15.0, rel=0.1)
    # At 128 px a 40 deg/s turn shifts the image by ~2 px over the exposure: found within 15 deg/s, the sign
    # right; a frame that does not turn reports no turn, and the speed search alone reports no yaw rate.
    assert r.yaw_rate_dps == pytest.approx(yaw_dps, abs=15.0) and (yaw_dps == 0) == (r.yaw_rate_dps == 0)
    assert ground_blur_speed(img, Camera(128, 128, f, exposure_s=0.036)).yaw_rate_dps is None


def test_ground_plane_vo_turn_and_sign():
    from velnet.baselines.per_frame import pair_motion

    tex = data.gravel().astype(np.float64)
    f, h, pitch, dt = 0.5 * 128 / np.tan(np.radians(40)), 1.65, 2.0, 0.1
    cam = Camera(128, 96, f, h, pitch, frame_interval_s=dt)
    a = _ground_view(tex, 128, 96, f, h, pitch, 10.0)
    for yaw_dps in (20.0, -20.0):
        psi = np.radians(yaw_dps) * dt
        r = 10.0 / np.radians(yaw_dps)  # 10 m/s along the arc of the turn
        b = _ground_view(tex, 128, 96, f, h, pitch, 10.0 + r * np.sin(psi), heading_rad=psi, x_m=r * (1 - np.cos(psi)))
        fwd, _, yaw = pair_motion(a, b, cam)
        assert fwd == pytest.approx(10.0, rel=0.05) and np.sign(yaw) == np.sign(yaw_dps), (fwd, yaw)
        back, _, yaw_back = pair_motion(b, a, cam)  # the same pair played backwards
        assert back == pytest.approx(-10.0, rel=0.05) and np.sign(yaw_back) == -np.sign(yaw_dps), (back, yaw_back)


def _fast_sequence(s: int, frames: int = 4):
    """Frames of sequence s of a 64 px `blurred` render at 18-30 m/s through the quickstart's 36 ms exposure
    (seed 101: benchmarks.vo_ambiguity's own), the camera of its pairs, and each frame's speed (m/s)."""
    from dataclasses import replace

    over = {"width": 64, "height": 64, "seed": 101, "n_sequences": 30, "frames_per_sequence": 4,
            "context_coupling": 0.0, "global_speed_mps": [18.0, 30.0]}
    cfg = preset_config("blurred", {**over, "exposure_s": 3 * preset_config("blurred", over).exposure_s})
    ctx = sequence_context(cfg, s)
    imgs = [render_frame(cfg, ctx, f) for f in range(frames)]
    cam = replace(Camera.from_render_config(cfg), frame_interval_s=1.0 / cfg.frame_rate_hz)
    return [a for a, _ in imgs], cam, [row["speed_mps"] for _, row in imgs]


def test_aliased_ground_is_unmeasured_with_two_frames_and_resolved_with_three():
    """At ~26 m/s through 36 ms the near ground blurs flat and "almost no motion" fits better than the truth: the
    pair is reported unmeasurable with both candidates; its neighbours' speeds pick the right one."""
    from velnet.baselines.ground_vo import ground_plane_motion, resolve_aliases

    frames, cam, speeds = _fast_sequence(5)
    motions = [ground_plane_motion(a, b, cam) for a, b in zip(frames[:-1], frames[1:])]
    aliased = motions[1]
    assert aliased.speed_mps is None and len(aliased.candidates_m) == 2 and " m or " in aliased.reason, aliased.reason
    truth = speeds[1]
    # the old search's number for it (its best minimum) was 5 m/s: a wrong number, not reported any more
    assert abs(abs(aliased.forward_m) / cam.frame_interval_s - truth) / truth > 0.5
    for k in (0, 2):  # its neighbours are ordinary pairs, measured as before
        assert motions[k].speed_mps is not None and motions[k].candidates_m == (motions[k].forward_m,)
        assert abs(motions[k].speed_mps - speeds[k]) / speeds[k] < 0.1
    resolved = resolve_aliases(motions, [cam.frame_interval_s] * 3)
    assert resolved[1][1] is None and abs(resolved[1][0] - truth) / truth < 0.1, resolved
    assert [v for v, _ in resolved][::2] == [motions[0].speed_mps, motions[2].speed_mps]


def test_resolve_aliases_needs_a_clear_neighbour():
    from velnet.baselines.ground_vo import GroundMotion, resolve_aliases

    def measured(v):
        return GroundMotion(v, v * 0.1, 0.0, 0.0, 0.6, 500, None, (v * 0.1,))

    amb = GroundMotion(None, 0.45, 0.0, 0.0, 0.5, 500, "two alignments fit: 0.45 m or 2.60 m", (0.45, 2.6))
    assert resolve_aliases([measured(25.0), amb], [0.1, 0.1])[1] == (pytest.approx(26.0), None)
    assert resolve_aliases([amb, measured(5.0)], [0.1, 0.1])[0] == (pytest.approx(4.5), None)
    # a neighbour halfway between the candidates cannot choose; alone, or after a break, nothing is chosen
    assert resolve_aliases([measured(15.3), amb], [0.1, 0.1])[1][0] is None
    assert resolve_aliases([amb], [0.1])[0] == (None, amb.reason)
    assert resolve_aliases([measured(25.0), None, amb], [0.1, 1.0, 0.1])[2][0] is None
    # three pairs, each with a refinement that left the forward-only search backwards: their in-range candidates
    # agree with each other (one speed fits them all), the backward ones are no answer
    chain = [GroundMotion(None, e, 0.0, 0.0, 0.5, 500, "alignments fit", (e, c), ((), ()), (-0.1, 4.0))
             for e, c in ((-0.37, 2.58), (-0.32, 2.75), (-0.29, 2.93))]
    assert [v for v, _ in resolve_aliases(chain, [0.1] * 3)] == pytest.approx([25.8, 27.5, 29.3])


def test_the_blind_reader_joins_the_study_baselines_on_frames_of_64_px(tiny_dataset):
    """exp1/exp4's baselines carry single_image_blind_ml where the frames are 64 px high or more (the least the
    ground-grid reader reads), not below."""
    from velnet.data import load_split
    from velnet.experiments.common import subset
    from velnet.study.baselines import baseline_scores

    cam = Camera.from_fov(48, 48, frame_interval_s=0.1).with_exposure(0.01)
    train, test = (load_split(tiny_dataset, part, (48, 48)) for part in ("train", "test"))
    assert "single_image_blind_ml" not in dict(baseline_scores(train, test, cam))
    large = subset(load_split(tiny_dataset, "test", (64, 64)), np.arange(2))
    rows = dict(baseline_scores(train, large, cam))
    assert "single_image_ground_blur" in rows and 0.0 <= rows["single_image_blind_ml"]["unmeasured_frac"] <= 1.0
