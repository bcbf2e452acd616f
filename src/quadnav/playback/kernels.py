"""Compiled loops of a log replay: the estimators run open loop on logged sensors.

Both loops walk a fixed grid of filter periods ``t_k = t_0 + k dt`` (``k = 1..N``) whose IMU
inputs are the mean specific force and rate over each period (:mod:`.inputs`), and take each
GNSS fix at the instant it was valid: a fix valid at ``t_0 + (k - 1) dt + s`` splits period
``k`` into a prediction over ``s``, the update, and a prediction over ``dt - s``. So the
filters see a fix where it was measured, not up to a period later (at 12 m/s a 20 ms period
is 0.24 m of position).

Both loops can start from any period ``k0`` with the state the full run had there, which is
how a denial sweep replays only its cuts (:func:`quadnav.playback.sweep`): the filters are
deterministic, so a cut started from the baseline's posterior at its first period is the same
to the bit as a whole-log replay with that cut (``tests/test_replay.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._jit import jit
from ..navigation.fused import (
    MON_CONS_NIS,
    MON_POS_VALID,
    POSITION_INVALID,
    fused_predict,
    fused_update,
)
from ..navigation.registry import (
    G_NEW,
    G_POS,
    G_POS_COV,
    G_SATS,
    G_VEL,
    G_VEL_COV,
    GNSS_WIDTH,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
    IMU_WIDTH,
)
from ..navigation.rotations import _rot_euler

#: Shortest prediction worth a call [s]: a fix within this of a period's end is taken there.
MIN_SPLIT_S = 1e-6


@jit
def fused_replay(
    kind,
    x,
    P,
    mon,
    k0,
    k1,
    j0,
    dt,
    f_body,
    omega_body,
    fix_period,
    fix_offset,
    fix_pos,
    fix_pcov,
    fix_vel,
    fix_vcov,
    fix_use,
    fc,
    ws,
    out_x,
    out_P,
    out_mon,
    out_status,
    fix_nis,
    fix_dof,
    fix_status,
    fix_innov,
):
    """Periods ``k0 .. k1-1`` of a fused filter of ``kind`` (``FUSED_UKF`` or ``FUSED_EKF``).

    ``x`` (n,), ``P`` (n, n), ``mon``: the posterior before period ``k0`` (updated in place).
    IMU: ``f_body``, ``omega_body`` (N, 3) mean specific force [m/s^2] and rate [rad/s], FLU.
    Fixes, sorted by time, from index ``j0``: ``fix_period`` (M,) the period they fall in,
    ``fix_offset`` (M,) [s] from that period's start; ``fix_pos`` (M, 3) [m, ENU] and
    ``fix_pcov`` (M, 3, 3); ``fix_vel`` (M, 3) [m/s] and ``fix_vcov``; ``fix_use`` (M,) bits
    1 (position) and 2 (velocity) to fuse, 0 for a fix hidden from the filter (a denial).

    Logs every period's posterior into ``out_x``, ``out_P``, ``out_mon`` and the or-ed status
    bits into ``out_status`` (``POSITION_INVALID`` as the posterior has it); and for every fix
    fused, its NIS before the gate (``fix_nis``, ``fix_dof``: the consistency test's, over
    every row offered), status bits and innovation (``fix_innov`` (M, 6), the rows offered,
    NaN after). Returns the index of the first fix after the last period run.
    """
    j = j0
    nfix = fix_period.shape[0]
    while j < nfix and fix_period[j] < k0:
        j += 1
    for k in range(k0, k1):
        t_in = 0.0
        st = 0
        while j < nfix and fix_period[j] == k:
            use = fix_use[j]
            if use != 0:
                s = fix_offset[j] - t_in
                if s > MIN_SPLIT_S:
                    st |= fused_predict(kind, x, P, mon, f_body[k], omega_body[k], s, fc, ws)
                    t_in = fix_offset[j]
                ust = fused_update(
                    kind,
                    x,
                    P,
                    mon,
                    fix_pos[j],
                    fix_pcov[j],
                    (use & 1) != 0,
                    fix_vel[j],
                    fix_vcov[j],
                    (use & 2) != 0,
                    fc,
                    ws,
                )
                st = (st & ~POSITION_INVALID) | ust
                m = (3 if (use & 1) != 0 else 0) + (3 if (use & 2) != 0 else 0)
                fix_nis[j] = mon[MON_CONS_NIS]
                fix_dof[j] = m
                fix_status[j] = ust
                for r in range(6):
                    fix_innov[j, r] = ws.innov[r] if r < m else np.nan
            j += 1
        rest = dt - t_in
        if rest > MIN_SPLIT_S:
            pst = fused_predict(kind, x, P, mon, f_body[k], omega_body[k], rest, fc, ws)
            st = (st & ~POSITION_INVALID) | pst
        out_x[k] = x
        out_P[k] = P
        out_mon[k] = mon
        if mon[MON_POS_VALID] == 0.0:
            st |= POSITION_INVALID
        else:
            st &= ~POSITION_INVALID
        out_status[k] = st
    return j


@jit
def strapdown_replay(
    x,
    P,
    k0,
    k1,
    j0,
    dt,
    f_body,
    euler,
    fix_period,
    fix_offset,
    fix_pos,
    fix_pcov,
    fix_vel,
    fix_vcov,
    fix_use,
    fix_sats,
    min_sats,
    gps_timeout_s,
    accel_psd,
    gravity,
    out_x,
    out_P,
    out_mode,
):
    """The paper's multimode navigation on a log: GPS mode takes each fix as the position (and
    its velocity), accelerometer mode dead-reckons from the last fix with the accelerometer.

    State ``x`` (9,): position [m, ENU], velocity [m/s], accelerometer bias [m/s^2, body];
    ``P`` (9, 9). In accelerometer mode each period integrates
    ``a = R(eta) (f - b) + g_vec``, ``p += v dt + a dt^2 / 2``, ``v += a dt`` with the
    attitude ``eta`` of the period (``euler`` (N, 3): the vehicle's AHRS, the attitude the
    paper's filter reads from its gyroscope), and propagates ``P`` with the same linear model:
    white accelerometer noise of PSD ``accel_psd`` [m^2/s^3] and the bias's prior, which is
    what the paper's accelerometer-mode filter (the ``inertial`` formulation) claims. A fix
    with at least ``min_sats`` satellites returns to GPS mode: position and velocity are the
    fix's (their covariance the fix's), the bias keeps its prior.

    Between fixes both modes integrate the accelerometer; the mode is GPS while the last
    usable fix is at most ``gps_timeout_s`` old (the selector's satellite test on each epoch).

    Logs ``out_x`` (N, 9), ``out_P`` (N, 9, 9), ``out_mode`` (N,) 0 GPS, 1 accelerometer.
    """
    since = 0.0
    j = j0
    nfix = fix_period.shape[0]
    while j < nfix and fix_period[j] < k0:
        j += 1
    F = np.zeros((9, 9))
    tmp = np.zeros((9, 9))
    for k in range(k0, k1):
        gps = False
        while j < nfix and fix_period[j] == k:
            if fix_use[j] != 0 and fix_sats[j] >= min_sats:
                gps = True
                for a in range(3):
                    x[a] = fix_pos[j, a]
                    for b in range(3):
                        P[a, b] = fix_pcov[j, a, b]
                        P[a, 3 + b] = 0.0
                        P[3 + b, a] = 0.0
                    for b in range(6, 9):
                        P[a, b] = 0.0
                        P[b, a] = 0.0
                if (fix_use[j] & 2) != 0:
                    for a in range(3):
                        x[3 + a] = fix_vel[j, a]
                        for b in range(3):
                            P[3 + a, 3 + b] = fix_vcov[j, a, b]
                        for b in range(6, 9):
                            P[3 + a, b] = 0.0
                            P[b, 3 + a] = 0.0
            j += 1
        since = 0.0 if gps else since + dt
        if not gps:
            R = _rot_euler(euler[k, 0], euler[k, 1], euler[k, 2])
            fb0 = f_body[k, 0] - x[6]
            fb1 = f_body[k, 1] - x[7]
            fb2 = f_body[k, 2] - x[8]
            acc = np.empty(3)
            for a in range(3):
                acc[a] = R[3 * a] * fb0 + R[3 * a + 1] * fb1 + R[3 * a + 2] * fb2
            acc[2] -= gravity
            for a in range(3):
                x[a] += x[3 + a] * dt + 0.5 * acc[a] * dt * dt
                x[3 + a] += acc[a] * dt
            # F = d(p, v, b)+ / d(p, v, b): p' = p + v dt - R b dt^2/2, v' = v - R b dt
            for a in range(9):
                for b in range(9):
                    F[a, b] = 1.0 if a == b else 0.0
            for a in range(3):
                F[a, 3 + a] = dt
                for b in range(3):
                    F[a, 6 + b] = -0.5 * R[3 * a + b] * dt * dt
                    F[3 + a, 6 + b] = -R[3 * a + b] * dt
            for a in range(9):
                for b in range(9):
                    s = 0.0
                    for c in range(9):
                        s += F[a, c] * P[c, b]
                    tmp[a, b] = s
            for a in range(9):
                for b in range(9):
                    s = 0.0
                    for c in range(9):
                        s += tmp[a, c] * F[b, c]
                    P[a, b] = s
            q = accel_psd
            for a in range(3):
                P[a, a] += q * dt * dt * dt / 3.0
                P[a, 3 + a] += q * dt * dt / 2.0
                P[3 + a, a] += q * dt * dt / 2.0
                P[3 + a, 3 + a] += q * dt
        out_x[k] = x
        out_P[k] = P
        out_mode[k] = 0 if since <= gps_timeout_s else 1
    return j


@numba.njit(cache=False)  # a registered step is a type of its own: not for the shared cache
def own_replay(
    step, consts, x, P, k0, k1, time_s, dt, n_avg, f_body, omega_body, fixes, fix_use, nav, cov,
    out_nav, out_cov,
):  # fmt: skip
    """Periods ``k0 .. k1-1`` of a registered estimator (:mod:`quadnav.navigation.registry`)
    through its interface, ``step(t, dt, imu, gnss, consts, x, P, nav, cov)``.

    Each period's IMU input is its mean specific force and rate (``f_body``, ``omega_body``
    (N, 3)) and ``n_avg``, the IMU samples a period holds. A fix valid inside the period
    splits it as the fused filters' replay does (:func:`fused_replay`): a call over the time
    up to the fix, with the fix (``G_NEW`` = 1, ``t`` its valid time), then a call over the
    rest without it; a fix within :data:`MIN_SPLIT_S` of the last call comes with ``dt`` = 0
    and no IMU samples. The samples count of a part is ``n_avg`` times its share of the
    period, at least 1. ``fixes`` = (period (M,), offset (M,) [s], position (M, 3) [m, ENU],
    its covariance (M, 3, 3), velocity (M, 3) [m/s], its covariance, satellites (M,)); a fix
    with ``fix_use`` 0 (a denial) is not handed on, one without bit 2 has no velocity (NaN
    velocity and covariance). ``time_s`` (N,) is the end of each period.

    Logs what the estimator reports after each period: ``out_nav`` (N, 12), ``out_cov``
    (N, 12, 12). ``x``, ``P``, ``nav`` and ``cov`` are carried in place.
    """
    period, offset, fpos, fpcov, fvel, fvcov, fsats = fixes
    imu = np.zeros(IMU_WIDTH)
    gnss = np.zeros(GNSS_WIDTH)
    j = 0
    nfix = period.shape[0]
    while j < nfix and period[j] < k0:
        j += 1
    for k in range(k0, k1):
        t_start = time_s[k] - dt
        for a in range(3):
            imu[I_FORCE + a] = f_body[k, a]
            imu[I_RATE + a] = omega_body[k, a]
        t_in = 0.0
        while j < nfix and period[j] == k:
            use = fix_use[j]
            if use != 0:
                s = offset[j] - t_in
                if s > MIN_SPLIT_S:
                    imu[I_SAMPLES] = max(1.0, math.floor(n_avg * s / dt + 0.5))
                else:
                    s = 0.0
                    imu[I_SAMPLES] = 0.0
                gnss[G_NEW] = 1.0
                vel = (use & 2) != 0
                for a in range(3):
                    gnss[G_POS + a] = fpos[j, a]
                    gnss[G_VEL + a] = fvel[j, a] if vel else np.nan
                    for b in range(3):
                        gnss[G_POS_COV + 3 * a + b] = fpcov[j, a, b]
                        gnss[G_VEL_COV + 3 * a + b] = fvcov[j, a, b] if vel else np.nan
                gnss[G_SATS] = fsats[j]
                step(t_start + offset[j], s, imu, gnss, consts, x, P, nav, cov)
                gnss[G_NEW] = 0.0
                if s > 0.0:
                    t_in = offset[j]
            j += 1
        rest = dt - t_in
        if rest > MIN_SPLIT_S:
            imu[I_SAMPLES] = max(1.0, math.floor(n_avg * rest / dt + 0.5))
            step(time_s[k], rest, imu, gnss, consts, x, P, nav, cov)
        out_nav[k] = nav
        out_cov[k] = cov
