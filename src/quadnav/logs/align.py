"""Aligning an IMU with a reference track it was not synchronised or aligned with.

A dataset that records an IMU and a reference track (an RTK receiver with the aircraft's own
attitude) on two devices leaves two unknowns that the files do not state: the **time offset**
between the two clocks and the **mounting rotation** of the IMU in the body. Both are estimated
here from the data alone, from quantities that both devices observe:

* The reference's attitude, differenced, gives the body's angular rate over each reference
  interval ``[t_k, t_k+1]``: ``omega_k = Log(R_k^T R_k+1) / (t_k+1 - t_k)`` [rad/s, body],
  the constant rate that turns ``R_k`` into ``R_k+1`` (:func:`reference_body_rates`).
* The gyro, averaged over the same interval (the exact counterpart of a difference of
  angles: :func:`interval_means`), measures the same rate in the sensor frame:
  ``omega_k ~= R_bs mean(gyro)``, with ``R_bs`` the sensor-to-body rotation.
* The reference's position, twice differenced, and its attitude give the specific force the
  accelerometer should feel, ``f_k = R_k^T (a_k + g e_z)`` (:func:`reference_specific_force`).

The norm of a rate vector does not depend on the frame it is written in, so the time offset is
found first, without knowing the mount (:func:`estimate_time_offset`); the mount is then the
rotation that best maps the time-aligned sensor vectors onto the reference's
(:func:`estimate_mount`, Wahba's problem solved by SVD).

Frames and units as in :mod:`.flightlog`: body FLU, world ENU, quadnav ZYX Euler angles [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..sensors.imu import G0

__all__ = [
    "Mount",
    "TimeOffset",
    "estimate_mount",
    "estimate_time_offset",
    "euler_from_matrix",
    "interval_means",
    "rate_correlation",
    "reference_body_rates",
    "reference_specific_force",
    "rotation_matrices",
    "rotation_vectors",
    "wahba",
]


# ------------------------------------------------------------------------------ rotations
def rotation_matrices(euler_rad) -> np.ndarray:
    """(N, 3, 3) body-to-world rotations ``Rz(yaw) Ry(pitch) Rx(roll)`` of (N, 3) quadnav
    Euler angles [rad] (the same matrix as :func:`quadnav.frames.rotation_body_to_world`)."""
    e = np.atleast_2d(np.asarray(euler_rad, dtype=float))
    cr, sr = np.cos(e[:, 0]), np.sin(e[:, 0])
    cp, sp = np.cos(e[:, 1]), np.sin(e[:, 1])
    cy, sy = np.cos(e[:, 2]), np.sin(e[:, 2])
    R = np.empty((e.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def euler_from_matrix(R) -> np.ndarray:
    """quadnav ZYX Euler angles ``(roll, pitch, yaw)`` [rad] of one 3x3 rotation."""
    R = np.asarray(R, dtype=float)
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def rotation_vectors(R) -> np.ndarray:
    """(N, 3) rotation vectors ``Log(R)`` [rad] (axis times angle) of (N, 3, 3) rotations.

    ``angle = acos((tr R - 1) / 2)``; the axis from the skew part, ``(R - R^T)^vee / (2 sin
    angle)``. Accurate for angles well below pi, which is what rotations between consecutive
    samples are."""
    R = np.asarray(R, dtype=float)
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(c)
    skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = np.sin(angle)
    scale = np.where(s > 1e-9, angle / (2.0 * np.where(s > 1e-9, s, 1.0)), 0.5)
    return skew * scale[:, None]


def wahba(observed, reference, weights=None) -> np.ndarray:
    """The rotation ``R`` that minimises ``sum_i w_i |reference_i - R observed_i|^2``.

    Wahba's problem, solved by SVD (the Kabsch algorithm): with ``B = sum_i w_i r_i o_i^T =
    U S V^T``, ``R = U diag(1, 1, det(U) det(V)) V^T`` (the last sign keeps ``det R = +1``).

    Parameters
    ----------
    observed, reference : (N, 3) arrays
        Vector pairs, each in its own frame (sensor, body).
    weights : (N,) array, optional
        Non-negative weights (all 1 by default).
    """
    o = np.asarray(observed, dtype=float)
    r = np.asarray(reference, dtype=float)
    w = np.ones(o.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    B = np.einsum("n,ni,nj->ij", w, r, o)
    U, _, Vt = np.linalg.svd(B)
    d = 1.0 if np.linalg.det(U) * np.linalg.det(Vt) > 0 else -1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


# ---------------------------------------------------------------- what both devices observe
def reference_body_rates(time_s, euler_rad, max_gap_factor: float = 3.0):
    """Body angular rates [rad/s, FLU] over each interval of a reference attitude track.

    ``omega_k = Log(R_k^T R_k+1) / (t_k+1 - t_k)``: exact for a constant rate within the
    interval, free of the small-angle Euler-rate approximation. Intervals longer than
    ``max_gap_factor`` median periods (gaps) are left out.

    Returns
    -------
    t_start, t_end : (M,) arrays [s]
    omega : (M, 3) array [rad/s]
    """
    t = np.asarray(time_s, dtype=float)
    R = rotation_matrices(euler_rad)
    dt = np.diff(t)
    keep = (dt > 0) & (dt <= max_gap_factor * np.median(dt))
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    omega = rotation_vectors(rel) / dt[:, None]
    return t[:-1][keep], t[1:][keep], omega[keep]


def interval_means(time_s, values, t_start, t_end):
    """Mean of a sampled signal over each interval ``[t_start_i, t_end_i]``.

    The signal is taken as piecewise linear between samples, so the mean is
    ``(C(t_end) - C(t_start)) / (t_end - t_start)`` with ``C`` its cumulative trapezoidal
    integral. Intervals not inside the samples' span are NaN.

    Returns
    -------
    means : (M, 3) array
    valid : (M,) bool array
    """
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(values, dtype=float)
    a = np.asarray(t_start, dtype=float)
    b = np.asarray(t_end, dtype=float)
    steps = 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None]
    cum = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(steps, axis=0)])
    ca = np.column_stack([np.interp(a, t, cum[:, j]) for j in range(v.shape[1])])
    cb = np.column_stack([np.interp(b, t, cum[:, j]) for j in range(v.shape[1])])
    valid = (a >= t[0]) & (b <= t[-1]) & (b > a)
    means = np.full(ca.shape, np.nan)
    means[valid] = (cb[valid] - ca[valid]) / (b[valid] - a[valid])[:, None]
    return means, valid


def reference_specific_force(time_s, pos_world_m, euler_rad, g: float = G0):
    """The specific force [m/s^2, body FLU] an accelerometer riding the reference feels.

    ``f_k = R_k^T (a_k + g e_z)`` with ``a_k`` the second difference of the ENU position on the
    (possibly uneven) time grid, ``2 ((p_k+1 - p_k)/h_k - (p_k - p_k-1)/h_k-1) / (h_k + h_k-1)``.
    The end samples have none.

    Returns
    -------
    t_start, t_end : (M,) arrays [s]
        The span each value stands for (midpoint to midpoint around its sample).
    force : (M, 3) array [m/s^2]
    """
    t = np.asarray(time_s, dtype=float)
    p = np.asarray(pos_world_m, dtype=float)
    h = np.diff(t)
    v = np.diff(p, axis=0) / h[:, None]
    acc = 2.0 * np.diff(v, axis=0) / (h[1:] + h[:-1])[:, None]
    R = rotation_matrices(np.asarray(euler_rad, dtype=float)[1:-1])
    force = np.einsum("nji,nj->ni", R, acc + np.array([0.0, 0.0, g]))
    ok = np.isfinite(force).all(axis=1)
    mids = 0.5 * (t[1:] + t[:-1])
    return mids[:-1][ok], mids[1:][ok], force[ok]


# -------------------------------------------------------------------------- time offset
@dataclass(frozen=True)
class TimeOffset:
    """The estimated clock offset: an event stamped ``t`` by the reference is stamped
    ``t + offset_s`` by the IMU.

    ``peak_correlation`` is the correlation of the rate norms at the offset (1 would be a
    perfect match), ``correlation_at_zero`` the same without shifting; ``intervals`` how many
    reference intervals entered the correlation."""

    offset_s: float
    peak_correlation: float
    correlation_at_zero: float
    intervals: int
    max_offset_s: float


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else float("nan")


def estimate_time_offset(
    imu_time_s, gyro_radps, ref_time_s, ref_euler_rad, max_offset_s: float = 1.5, step_s=None
) -> TimeOffset:
    """The constant offset between an IMU's clock and a reference attitude track's.

    Method: the angular-rate norm does not depend on the frame, so it compares across an
    unknown mount. For each candidate offset ``tau`` on a grid of step ``step_s`` (the IMU's
    median sample period by default) over ``[-max_offset_s, max_offset_s]``,
    ``c(tau) = corr(|mean gyro over [t_k + tau, t_k+1 + tau]|, |omega_k|)`` over the reference
    intervals that stay inside the IMU's span for every ``tau`` (Pearson correlation). The peak
    ``c_i`` is refined to sub-sample by the parabola through ``c_i-1, c_i, c_i+1``:
    ``tau* = tau_i + step (c_i-1 - c_i+1) / (2 (c_i-1 - 2 c_i + c_i+1))``.

    Parameters
    ----------
    imu_time_s : (N,) array [s]
    gyro_radps : (N, 3) array [rad/s], any sensor frame
    ref_time_s : (M,) array [s]
    ref_euler_rad : (M, 3) array, quadnav ZYX angles [rad]

    Raises
    ------
    ValueError
        Fewer than 20 reference intervals overlap the IMU at every candidate offset.
    """
    t = np.asarray(imu_time_s, dtype=float)
    gyro = np.asarray(gyro_radps, dtype=float)
    step = float(np.median(np.diff(t))) if step_s is None else float(step_s)
    a, b, omega = reference_body_rates(ref_time_s, ref_euler_rad)
    inside = (a - max_offset_s >= t[0]) & (b + max_offset_s <= t[-1])
    if inside.sum() < 20:
        raise ValueError(
            f"only {int(inside.sum())} reference intervals overlap the IMU's "
            f"{t[0]:.2f}..{t[-1]:.2f} s within +-{max_offset_s:g} s; at least 20 are needed"
        )
    a, b, ref_norm = a[inside], b[inside], np.linalg.norm(omega[inside], axis=1)
    n = int(math.floor(max_offset_s / step))
    taus = np.arange(-n, n + 1) * step
    cs = np.empty(taus.size)
    for i, tau in enumerate(taus):
        means, _ = interval_means(t, gyro, a + tau, b + tau)
        cs[i] = _corr(np.linalg.norm(means, axis=1), ref_norm)
    i = int(np.nanargmax(cs))
    tau = float(taus[i])
    if 0 < i < taus.size - 1:
        c0, c1, c2 = cs[i - 1], cs[i], cs[i + 1]
        den = c0 - 2.0 * c1 + c2
        if den < 0:  # a maximum: the parabola opens downwards
            tau += step * (c0 - c2) / (2.0 * den)
    m0, _ = interval_means(t, gyro, a, b)
    c_zero = _corr(np.linalg.norm(m0, axis=1), ref_norm)
    return TimeOffset(float(tau), float(cs[i]), c_zero, int(a.size), float(max_offset_s))


# -------------------------------------------------------------------------------- mount
@dataclass(frozen=True)
class Mount:
    """The estimated sensor-to-body rotation ``v_body = rotation @ v_sensor``.

    ``roll_deg, pitch_deg, yaw_deg`` are its quadnav ZYX angles; ``gyro_only_deg`` the same
    from the gyro pairs alone; ``gravity_residual_deg`` the angle between the rotated mean
    specific force and the reference's; ``gyro_residual_radps`` the RMS of
    ``omega_ref - R mean(gyro)`` per axis."""

    rotation: np.ndarray
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    gyro_only_deg: tuple[float, float, float]
    gravity_residual_deg: float
    gyro_residual_radps: tuple[float, float, float]
    intervals: int


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    c = float(u @ v) / (np.linalg.norm(u) * np.linalg.norm(v))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def estimate_mount(
    imu_time_s, gyro_radps, accel_mps2, ref_time_s, ref_euler_rad, ref_pos_m=None,
    offset_s: float = 0.0, g: float = G0,
) -> Mount:  # fmt: skip
    """The rotation from the IMU's sensor frame to the reference's body frame (FLU).

    Method (Wahba's problem, :func:`wahba`, with two sets of vector pairs):

    1. every reference interval: the reference body rate ``omega_k`` against the gyro's mean
       over the same interval shifted by ``offset_s`` (:func:`estimate_time_offset`);
    2. one pair for gravity: the mean over the track of the reference's specific force
       (:func:`reference_specific_force`, needs ``ref_pos_m``) against the mean of the
       accelerometer over the same spans. Averaging the pair over the track keeps the second
       difference's noise out; it fixes roll and pitch of the mount independently of the gyro.

    Each set is weighted to the same total, ``w = 1 / sum |r_i| |o_i|`` over its pairs, so the
    gyro's many pairs do not drown the single gravity pair.
    """
    t = np.asarray(imu_time_s, dtype=float)
    a, b, omega = reference_body_rates(ref_time_s, ref_euler_rad)
    gm, ok = interval_means(t, gyro_radps, a + offset_s, b + offset_s)
    gm, omega = gm[ok], omega[ok]
    if gm.shape[0] < 10:
        raise ValueError(f"only {gm.shape[0]} reference intervals overlap the IMU")
    w_gyro = np.full(
        gm.shape[0], 1.0 / np.sum(np.linalg.norm(gm, axis=1) * np.linalg.norm(omega, axis=1))
    )
    R_gyro = wahba(gm, omega, w_gyro)
    obs, ref, wts = [gm], [omega], [w_gyro]
    f_obs = f_ref = None
    if ref_pos_m is not None and np.isfinite(ref_pos_m).all():
        fa, fb, force = reference_specific_force(ref_time_s, ref_pos_m, ref_euler_rad, g)
        am, ok = interval_means(t, accel_mps2, fa + offset_s, fb + offset_s)
        if ok.sum() >= 10:
            f_obs, f_ref = am[ok].mean(axis=0), force[ok].mean(axis=0)
            obs.append(f_obs[None])
            ref.append(f_ref[None])
            wts.append(np.array([1.0 / (np.linalg.norm(f_obs) * np.linalg.norm(f_ref))]))
    R = wahba(np.vstack(obs), np.vstack(ref), np.concatenate(wts)) if len(obs) > 1 else R_gyro
    angles = np.degrees(euler_from_matrix(R))
    res = omega - gm @ R.T
    grav = float("nan") if f_obs is None else _angle_deg(R @ f_obs, f_ref)
    return Mount(
        rotation=R,
        roll_deg=float(angles[0]),
        pitch_deg=float(angles[1]),
        yaw_deg=float(angles[2]),
        gyro_only_deg=tuple(float(v) for v in np.degrees(euler_from_matrix(R_gyro))),
        gravity_residual_deg=grav,
        gyro_residual_radps=tuple(float(v) for v in np.sqrt(np.mean(res**2, axis=0))),
        intervals=int(gm.shape[0]),
    )


def rate_correlation(
    imu_time_s, gyro_radps, ref_time_s, ref_euler_rad, offset_s=0.0, rotation=None
):
    """Per-axis Pearson correlation of the gyro (rotated by ``rotation``, shifted by
    ``offset_s``, averaged over each reference interval) with the reference's body rates:
    how well the two agree, 1 being perfect. (3,) array."""
    a, b, omega = reference_body_rates(ref_time_s, ref_euler_rad)
    gm, ok = interval_means(imu_time_s, gyro_radps, a + offset_s, b + offset_s)
    gm, omega = gm[ok], omega[ok]
    if rotation is not None:
        gm = gm @ np.asarray(rotation, dtype=float).T
    return np.array([_corr(gm[:, j], omega[:, j]) for j in range(3)])
