"""Smooth camera trajectories sampled on a fine time grid: car, drone, to-and-fro, and the motions that blur by
rotation (a hand-held camera, a turning car, an agile drone).

Every trajectory gives, at any time t (s), the camera centre (m), camera-to-world
rotation, world-frame velocity (m/s) and yaw rate (rad/s). Poses are integrated
from the velocity profile, so positions and velocity agree by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .poses import camera_to_world_rotation

GRID_DT_S = 0.001


def _cumtrapz(y: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative trapezoidal integral along axis 0, starting at 0."""
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt, axis=0)
    return out


@dataclass
class Trajectory:
    """A trajectory tabulated on a uniform time grid; query with linear interpolation."""

    t_s: np.ndarray  # (n,)
    position_m: np.ndarray  # (n, 3) world
    velocity_mps: np.ndarray  # (n, 3) world
    yaw_rad: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    yaw_rate_rps: np.ndarray

    def _interp(self, arr: np.ndarray, t: float) -> np.ndarray:
        """Linear interpolation of a tabulated quantity at time t."""
        i = np.clip((t - self.t_s[0]) / GRID_DT_S, 0, len(self.t_s) - 1.000001)
        i0 = int(np.floor(i))
        f = i - i0
        return arr[i0] * (1 - f) + arr[i0 + 1] * f

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(camera-to-world rotation (3, 3), camera centre (3,)) at time t."""
        R = camera_to_world_rotation(float(self._interp(self.yaw_rad, t)), float(self._interp(self.pitch_rad, t)),
                                     float(self._interp(self.roll_rad, t)))
        return R, self._interp(self.position_m, t)

    def velocity(self, t: float) -> np.ndarray:
        """World-frame velocity (3,) in m/s at time t."""
        return self._interp(self.velocity_mps, t)

    def yaw_rate(self, t: float) -> float:
        """Yaw rate in rad/s at time t."""
        return float(self._interp(self.yaw_rate_rps, t))

    def angular_velocity_cam(self, t: float, h_s: float = 1e-4) -> np.ndarray:
        """Angular velocity (3,) in rad/s about the camera's own x (right), y (down), z (forward) axes at time t.

        The body-frame rate of the camera-to-world rotation R: the skew matrix R^T dR/dt, with dR/dt a
        central difference over +-h_s (the attitude angles are piecewise linear on the 1 ms grid).
        """
        (Ra, _), (Rb, _), (R, _) = self.pose(t - h_s), self.pose(t + h_s), self.pose(t)
        W = R.T @ (Rb - Ra) / (2 * h_s)
        W = 0.5 * (W - W.T)  # the skew part: what is left is second-order in h_s
        return np.array([W[2, 1], W[0, 2], W[1, 0]])

    def reversed(self) -> Trajectory:
        """The same path and poses travelled backwards in time: position(t) = P(T - t), velocity and rates negated."""
        return Trajectory(self.t_s, self.position_m[::-1].copy(), -self.velocity_mps[::-1], self.yaw_rad[::-1].copy(),
                          self.pitch_rad[::-1].copy(), self.roll_rad[::-1].copy(), -self.yaw_rate_rps[::-1])

    def rotation_only(self) -> Trajectory:
        """The same attitudes with the camera held at its mean position: every velocity zero (motion_parts)."""
        pos = np.broadcast_to(self.position_m.mean(axis=0), self.position_m.shape).copy()
        return Trajectory(self.t_s, pos, np.zeros_like(self.velocity_mps), self.yaw_rad, self.pitch_rad,
                          self.roll_rad, self.yaw_rate_rps)

    def translation_only(self) -> Trajectory:
        """The same path with the attitude held at its mean: every angular velocity zero (motion_parts)."""
        def hold(a):
            return np.full_like(a, a.mean())

        return Trajectory(self.t_s, self.position_m, self.velocity_mps, hold(self.yaw_rad), hold(self.pitch_rad),
                          hold(self.roll_rad), np.zeros_like(self.yaw_rate_rps))

    @property
    def z_extent_m(self) -> tuple[float, float]:
        """Smallest and largest world z visited."""
        return float(self.position_m[:, 2].min()), float(self.position_m[:, 2].max())


def _grid(duration_s: float) -> np.ndarray:
    """Uniform time grid from 0 to duration_s."""
    return np.arange(int(np.ceil(duration_s / GRID_DT_S)) + 2) * GRID_DT_S


def _speed_profile(rng, t, lo, hi, variation):
    """Smooth speed in [lo, hi]: a mean plus a sinusoid of relative amplitude `variation`."""
    amp = min(variation * (hi - lo) * rng.uniform(0.3, 1.0), (hi - lo) / 2)
    v0 = rng.uniform(lo + amp, hi - amp) if hi - lo > 2 * amp else 0.5 * (lo + hi)
    omega = 2 * np.pi / rng.uniform(4.0, 12.0)
    phase = rng.uniform(0, 2 * np.pi)
    return v0 + amp * np.sin(omega * t + phase)


def car_trajectory(rng, duration_s, speed_range, variation, sway_m, sway_wavelength_m, height_m, pitch_rad,
                   lane_x_m):
    """Planar driving: a smooth speed profile along a gently swaying lane, no roll.

    The lateral offset is a function of distance travelled, x(s) = A sin(2 pi s / lambda + phi), so the
    pose seen in any one frame has the same distribution whatever the speed: no static cue to speed.
    Heading follows the path (tan psi = dx/ds) and the yaw rate is dpsi/ds times the speed.
    """
    t = _grid(duration_s)
    v = _speed_profile(rng, t, *speed_range, variation)
    amp = sway_m * rng.uniform(0, 1)
    k = 2 * np.pi / rng.uniform(*sway_wavelength_m)
    phase = rng.uniform(0, 2 * np.pi)
    s = _cumtrapz(v, GRID_DT_S) + rng.uniform(0, 1000.0)  # distance along the road (m), random origin
    slope = amp * k * np.cos(k * s + phase)  # dx/ds
    yaw = np.arctan(slope)
    dyaw_ds = -amp * k * k * np.sin(k * s + phase) / (1 + slope ** 2)
    yaw_rate = dyaw_ds * v
    vel = np.stack([v * np.sin(yaw), np.zeros_like(v), v * np.cos(yaw)], axis=1)
    # Start at a random point of the road, so the phase of periodic markings says nothing about the speed.
    pos = _cumtrapz(vel, GRID_DT_S) + np.array([lane_x_m + amp * np.sin(k * s[0] + phase), height_m,
                                                rng.uniform(0.0, 500.0)])
    zeros = np.zeros_like(t)
    return Trajectory(t, pos, vel, yaw, zeros + pitch_rad, zeros, yaw_rate)


def drone_trajectory(rng, duration_s, speed_range, height_m=1.5, attitude_from_speed=True):
    """3-D flight: a sum of sinusoids per axis scaled to a peak speed; tilt follows acceleration.

    The acceleration scales with the peak speed, so the tilt a frame shows tracks speed. With
    attitude_from_speed False the tilt is that of the same flight flown at a peak drawn on its own
    from the same range: the same distribution of tilts, carrying nothing about this flight's speed.
    """
    t = _grid(duration_s)
    vel = np.zeros((len(t), 3))
    for axis, scale in ((0, 1.0), (1, 0.4), (2, 1.0)):
        for _ in range(3):
            vel[:, axis] += scale * rng.uniform(0.2, 1.0) * np.sin(2 * np.pi / rng.uniform(2.0, 8.0) * t
                                                                   + rng.uniform(0, 6.3))
    peak = rng.uniform(max(speed_range[0], 0.2), max(speed_range[1], 0.2))
    vel *= peak / np.linalg.norm(vel, axis=1).max()
    pos = _cumtrapz(vel, GRID_DT_S)
    pos -= pos.mean(axis=0)
    pos += np.array([rng.uniform(-2, 2), height_m, rng.uniform(-2, 2)])
    yaw = rng.uniform(0, 2 * np.pi) + 0.4 * np.sin(2 * np.pi / rng.uniform(6.0, 12.0) * t + rng.uniform(0, 6.3))
    yaw_rate = np.gradient(yaw, GRID_DT_S)
    acc = np.gradient(vel, GRID_DT_S, axis=0)
    if not attitude_from_speed:  # drawn last, so the coupled flight's draws stay as they were
        acc *= rng.uniform(max(speed_range[0], 0.2), max(speed_range[1], 0.2)) / peak
    # A multirotor tilts into its acceleration: forward acceleration pitches the nose down.
    fwd = acc[:, 0] * np.sin(yaw) + acc[:, 2] * np.cos(yaw)
    lat = acc[:, 0] * np.cos(yaw) - acc[:, 2] * np.sin(yaw)
    pitch = np.clip(np.arctan(fwd / 9.81), -0.35, 0.35)
    roll = np.clip(np.arctan(lat / 9.81), -0.35, 0.35)
    return Trajectory(t, pos, vel, yaw, pitch, roll, yaw_rate)


def to_and_fro_trajectory(rng, duration_s, speed_range, height_m, pitch_rad, lane_x_m):
    """Linear motion back and forth along the road: v(t) = A cos(w t + phi); only the speed varies."""
    t = _grid(duration_s)
    A = rng.uniform(*speed_range)
    omega = 2 * np.pi / rng.uniform(4.0, 10.0)
    phase = rng.uniform(0, 2 * np.pi)
    v = A * np.cos(omega * t + phase)
    vel = np.stack([np.zeros_like(v), np.zeros_like(v), v], axis=1)
    pos = _cumtrapz(vel, GRID_DT_S)
    # Centre the swing at a random point, so where the camera is says little about how fast it swings.
    pos[:, 2] -= pos[:, 2].mean() - rng.uniform(-15.0, 15.0)
    pos += np.array([lane_x_m, height_m, 0.0])
    zeros = np.zeros_like(t)
    return Trajectory(t, pos, vel, zeros, zeros + pitch_rad, zeros, zeros)


# Hand-held shake: angular velocity about each axis a sum of sinusoids of 0.5-4 Hz (the band of hand tremor,
# gait and deliberate re-aiming) scaled to an RMS rate; its peaks reach about 3x the RMS.
SHAKE_BAND_HZ = (0.5, 4.0)
SHAKE_COMPONENTS = 6


def shake_angles(rng, t: np.ndarray, rms_rps: float) -> np.ndarray:
    """Attitude offsets (3, n) in rad (yaw, pitch, roll) whose rates each have RMS `rms_rps` rad/s.

    Angles are A_k sin(w_k t + phi_k), so the rate is A_k w_k cos(...) with mean square sum (A_k w_k)^2 / 2:
    the amplitudes are drawn, then scaled so that sum equals rms_rps^2. The attitude stays within a few
    degrees of its mean (the camera keeps looking where it points), however fast it turns.
    """
    out = np.zeros((3, len(t)))
    for axis in range(3):
        w = 2 * np.pi * rng.uniform(*SHAKE_BAND_HZ, SHAKE_COMPONENTS)
        a = rng.uniform(0.2, 1.0, SHAKE_COMPONENTS)  # rate amplitudes before scaling
        a *= rms_rps / np.sqrt(0.5 * np.sum(a ** 2))
        phase = rng.uniform(0, 2 * np.pi, SHAKE_COMPONENTS)
        out[axis] = np.sum((a / w)[:, None] * np.sin(w[:, None] * t[None] + phase[:, None]), axis=0)
    return out


def handheld_trajectory(rng, duration_s, speed_range, height_m, pitch_rad, lane_x_m, rms_rps):
    """A camera carried by a walking person: forward walk with step bob and sway, and hand-held shake.

    Forward speed is a smooth profile in speed_range (0.5-2 m/s walking); the camera bobs 2-4 cm up and down
    at the step rate (1.6-2.2 Hz) and sways 1-3 cm sideways at half of it, as gait does; its attitude is a
    slow look around (+-0.3 rad of yaw over 5-10 s) plus shake_angles at rms_rps about every axis.
    """
    t = _grid(duration_s)
    v = np.clip(_speed_profile(rng, t, *speed_range, 0.3), 0.0, None)
    step_hz = rng.uniform(1.6, 2.2)
    bob_m, sway_m = rng.uniform(0.02, 0.04), rng.uniform(0.01, 0.03)
    ph = rng.uniform(0, 2 * np.pi, 2)
    w = 2 * np.pi * step_hz
    # Up is -y in the world (the camera frame's y points down): the bob's velocity is the derivative of its offset.
    vel = np.stack([sway_m * 0.5 * w * np.cos(0.5 * w * t + ph[0]), -bob_m * w * np.cos(w * t + ph[1]), v], axis=1)
    pos = _cumtrapz(vel, GRID_DT_S) + np.array([lane_x_m + rng.uniform(-1.0, 1.0), height_m, rng.uniform(0.0, 300.0)])
    look = 0.3 * rng.uniform(0.3, 1.0) * np.sin(2 * np.pi / rng.uniform(5.0, 10.0) * t + rng.uniform(0, 2 * np.pi))
    yaw, pitch, roll = shake_angles(rng, t, rms_rps)
    yaw = yaw + look
    return Trajectory(t, pos, vel, yaw, pitch + pitch_rad, roll, np.gradient(yaw, GRID_DT_S))


def turning_car_trajectory(rng, duration_s, speed_range, yaw_rate_max_rps, height_m, pitch_rad, lane_x_m,
                           max_offset_m=1.5):
    """A car through S-bends: heading a smooth oscillation whose yaw rate peaks at up to yaw_rate_max_rps.

    The heading is psi(t) = (r / w) sin(w t + phi), r the peak yaw rate drawn up to yaw_rate_max_rps and w chosen
    so the lateral excursion (about v r / w^2) stays within max_offset_m of the lane: the camera stays on the
    road of the renderer's straight streets while it turns as through junction bends, 3-15 m/s.
    """
    t = _grid(duration_s)
    v = _speed_profile(rng, t, *speed_range, 0.2)
    r = rng.uniform(0.3, 1.0) * yaw_rate_max_rps
    w = max(np.sqrt(float(v.max()) * r / max_offset_m), 2 * np.pi / 6.0)
    yaw = (r / w) * np.sin(w * t + rng.uniform(0, 2 * np.pi))
    vel = np.stack([v * np.sin(yaw), np.zeros_like(v), v * np.cos(yaw)], axis=1)
    pos = _cumtrapz(vel, GRID_DT_S)
    pos += np.array([lane_x_m - pos[:, 0].mean(), height_m, rng.uniform(0.0, 500.0)])
    zeros = np.zeros_like(t)
    return Trajectory(t, pos, vel, yaw, zeros + pitch_rad, zeros, np.gradient(yaw, GRID_DT_S))


def agile_drone_trajectory(rng, duration_s, speed_range, rms_rps, height_m=1.5):
    """The drone's flight (drone_trajectory) with aggressive attitude changes: shake_angles at rms_rps added."""
    base = drone_trajectory(rng, duration_s, speed_range, height_m)
    yaw, pitch, roll = shake_angles(rng, base.t_s, rms_rps)
    yaw = base.yaw_rad + yaw
    return Trajectory(base.t_s, base.position_m, base.velocity_mps, yaw, base.pitch_rad + pitch, base.roll_rad + roll,
                      np.gradient(yaw, GRID_DT_S))
