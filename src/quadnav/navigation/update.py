"""The fused filters' measurement sources, and the paper UKF's (issue 8, item 2).

The correction itself is one path for GNSS and every source of
:mod:`quadnav.navigation.sources`, in :mod:`quadnav.navigation.fused` ("Measurement update"):

1. the sample ``z`` (m,) and ``R`` (m, m), from its sensor side;
2. :func:`~quadnav.navigation.fused.predict_measurement`: the EKF evaluates ``h(x)`` and the
   Jacobian ``H`` (m, n) w.r.t. the error coordinates and forms ``S = H P H^T + R``; the UKF
   draws sigma points on the group, evaluates ``h`` on each and takes their moments,
   ``S = P_zz + R``;
3. the gate (:func:`~quadnav.navigation.fused.gate_ratio`): PX4's per-row innovation test
   ``nu_i^2 / (gate^2 S_ii) <= 1``, here for every row of the sample, which is fused whole or
   rejected whole (and counted); GNSS gates its position and velocity as two groups;
4. :func:`~quadnav.navigation.fused.fuse_rows`: the Kalman step ``d`` in the error coordinates
   -- EKF: gain from Cholesky solves of ``S``, covariance in Joseph form
   ``(I - K H) P (I - K H)^T + K R K^T``; UKF: the cross covariance of the sigma points
   (:func:`quadnav.navigation.paper_ukf.ukf_correct`) -- applied on the group with the
   covariance transport.

This module runs it for the bank's fresh samples (:func:`update_sources`, each source with its
monitor row and its event runs, :func:`note_gate`). An accepted sample of a source that fixes
the position (:func:`source_fixes_position`: the ranging stations and the beacons) restarts the
dead-reckoning clock as an accepted GNSS fix does (PX4 counts every aiding source that
constrains the horizontal position against ``EKF2_NOAID_TOUT``), so the position stays valid
through a GNSS outage while they are seen. The paper's UKF consumes the same sources with its
own state layout (:func:`paper_update_sources`).
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from ..frames import wrap_angle
from .fused import I_ATT as I_ATT_F
from .fused import I_POS as I_POS_F
from .fused import I_VEL as I_VEL_F
from .fused import (
    MON_POS_VALID,
    MON_T_SINCE_POS_S,
    OK,
    SOURCE_REJECTED,
    FusionConsts,
    FusionWorkspace,
    fuse_rows,
    gate_ratio,
    predict_measurement,
)
from .paper_ukf import (
    REPAIRED,
    UPDATE_SKIPPED,
    UKFConsts,
    UKFWorkspace,
    sigma_points,
    symmetrize,
    ukf_correct,
    unscented_moments,
)
from .rotations import _rot_euler
from .sources import (
    SEV_REJECTED,
    SEV_RESUMED,
    SMON_CAL,
    SMON_CAL_DONE,
    SMON_EVENT,
    SMON_N_ACCEPTED,
    SMON_N_REJECTED,
    SMON_NIS,
    SMON_REJECT_RUN,
    SMON_RUN_LENGTH,
    SMON_T_CAL,
    SMON_TEST_RATIO,
    SourceBank,
    source_fixes_position,
    source_h,
)


@jit
def note_gate(bank: SourceBank, s: int, ratio: float) -> bool:
    """Count the gate's verdict on a sample of source ``s`` (test ratio ``ratio``, > 1 or NaN:
    rejected) in its monitor row; returns True if rejected.

    For the event log, ``SMON_EVENT`` says whether this sample began a run of rejections or
    ended one (``SMON_RUN_LENGTH`` samples long): two events per run, however long, so a
    source that fails for minutes does not fill the event buffer.
    """
    mon = bank.mon[s]
    if not ratio <= 1.0:  # also NaN
        mon[SMON_N_REJECTED] += 1.0
        if mon[SMON_REJECT_RUN] == 0.0:
            mon[SMON_EVENT] = SEV_REJECTED
        mon[SMON_REJECT_RUN] += 1.0
        return True
    if mon[SMON_REJECT_RUN] > 0.0:
        mon[SMON_EVENT] = SEV_RESUMED
        mon[SMON_RUN_LENGTH] = mon[SMON_REJECT_RUN]
        mon[SMON_REJECT_RUN] = 0.0
    return False


@jit
def source_update(kind: int, x: np.ndarray, P: np.ndarray, bank: SourceBank, s: int,
                  fc: FusionConsts, ws: FusionWorkspace) -> int:  # fmt: skip
    """Fuse the latest sample of source ``s`` of the bank (module docstring).

    ``x`` (n,), ``P`` (n, n): the fused state with the aid states, updated in place. Returns
    status bits: ``REPAIRED``, ``UPDATE_SKIPPED``, :data:`SOURCE_REJECTED`. The source's monitor
    row ``bank.mon[s]`` counts accepted and rejected samples and keeps the last test ratio and
    NIS.
    """
    m = bank.dim[s]
    z, R = ws.z, ws.R
    for b in range(m):
        z[b] = bank.z[s, b]
        for c in range(m):
            R[b, c] = bank.R[s, b, c]
    code, par, a0 = bank.code[s], bank.par[s], bank.aid0[s]
    status = predict_measurement(kind, x, P, code, par, a0, m, fc, ws) & REPAIRED
    ratio = gate_ratio(ws.innov, ws.S, 0, m, bank.gate[s])  # one group: fused whole or not
    bank.mon[s, SMON_TEST_RATIO] = ratio
    if note_gate(bank, s, ratio):
        return status | SOURCE_REJECTED
    ws.keep[:m] = True
    st, nis, _ = fuse_rows(kind, x, P, m, fc, ws)
    if st != OK:
        return status | st
    bank.mon[s, SMON_N_ACCEPTED] += 1.0
    bank.mon[s, SMON_NIS] = nis
    return status


@jit
def update_sources(kind: int, x: np.ndarray, P: np.ndarray, bank: SourceBank,
                   fc: FusionConsts, ws: FusionWorkspace, mon: np.ndarray) -> int:  # fmt: skip
    """Fuse every fresh sample of the bank, in bank order; returns the or-ed status bits.
    An accepted sample of a position-fixing source restarts the dead-reckoning clock of the
    filter's monitor ``mon`` (module docstring)."""
    status = OK
    for s in range(bank.code.shape[0]):
        if bank.fresh[s]:
            bank.fresh[s] = False
            st = source_update(kind, x, P, bank, s, fc, ws)
            status |= st
            if st & (SOURCE_REJECTED | UPDATE_SKIPPED) == 0 and source_fixes_position(bank.code[s]):
                mon[MON_T_SINCE_POS_S] = 0.0
                mon[MON_POS_VALID] = 1.0
    return status


# --------------------------------------------------------------------------------------------
# The paper's UKF consuming the sources (``estimator.fuse_sources``)

#: Aid-state slots a source may use in the fused layout the paper UKF builds for its ``h``.
PAPER_AID_SLOTS = 8


@jit
def _paper_to_fused_layout(x: np.ndarray, xf: np.ndarray, rot: np.ndarray) -> None:
    """The paper UKF's state ``x`` (position, Euler attitude, velocity, rates[, accelerometer
    bias]) in the fused filters' layout ``xf`` (position, velocity, attitude, biases, aid
    states; :mod:`quadnav.navigation.fused`), which every source's ``h`` reads, and its
    body-to-world rotation ``rot`` (row-major). The IMU biases stay zero: the paper UKF has no
    gyro bias, and no source observes them."""
    for j in range(3):
        xf[I_POS_F + j] = x[j]
        xf[I_VEL_F + j] = x[6 + j]
        xf[I_ATT_F + j] = x[3 + j]
    R0 = _rot_euler(x[3], x[4], x[5])
    for j in range(9):
        rot[j] = R0[j]


@jit
def paper_source_update(x: np.ndarray, P: np.ndarray, t: float, bank: SourceBank, s: int,
                        lam: float, wm: np.ndarray, wc: np.ndarray, angle_mask: np.ndarray,
                        L: np.ndarray, chi: np.ndarray, dev: np.ndarray) -> int:  # fmt: skip
    """Fuse the latest sample of source ``s`` into the paper UKF's ``(x, P)`` (12 or 15 states;
    ``lam``, ``wm``, ``wc``, work arrays ``L``, ``chi``, ``dev`` of that size).

    The paper's filter has no aid states, so a source's first aid state (the barometer's
    offset) is *calibrated* at its first sample, taken on the ground at the known start state:
    ``b = z_0 - h(x_0)`` (as an autopilot zeroes its barometer before take-off), and held.
    The drift it then accumulates is unmodelled noise, added to ``R``: its random-walk density
    times the time since calibration, ``R + q_b (t - t_0)`` (a one-row source only; others are
    held at zero without inflation). The correction is the unscented one
    (:func:`quadnav.navigation.paper_ukf.ukf_correct`) with the source's own ``h`` on every
    sigma point, after the same per-row gate as the fused filters (:func:`note_gate`).
    Returns status bits as :func:`source_update` does.
    """
    n = x.shape[0]
    m = bank.dim[s]
    code, par, a0 = bank.code[s], bank.par[s], bank.aid0[s]
    mon = bank.mon[s]
    xf = np.zeros(a0 + PAPER_AID_SLOTS)
    rot = np.empty(9)
    calibrated = bank.n_aid[s] == 1 and m == 1
    if mon[SMON_CAL_DONE] == 0.0:
        mon[SMON_CAL_DONE] = 1.0
        mon[SMON_T_CAL] = t
        if calibrated:
            _paper_to_fused_layout(x, xf, rot)
            z0 = np.empty(m)
            source_h(code, par, a0, xf, rot, z0)
            mon[SMON_CAL] = bank.z[s, 0] - z0[0]
        return OK  # the calibration sample carries no information about the state
    status = sigma_points(x, P, lam, L, chi) & REPAIRED
    npts = chi.shape[0]
    zchi = np.empty((npts, m))
    for i in range(npts):
        _paper_to_fused_layout(chi[i], xf, rot)
        if calibrated:
            xf[a0] = mon[SMON_CAL]
        source_h(code, par, a0, xf, rot, zchi[i])
    zpred = np.empty(m)
    S = np.empty((m, m))
    zdev = np.empty((npts, m))
    unscented_moments(zchi, wm, wc, np.zeros(m, dtype=np.bool_), np.zeros(m), zpred, S, zdev)
    for b in range(m):
        for c in range(m):
            S[b, c] += bank.R[s, b, c]
    if calibrated:
        S[0, 0] += bank.aid_psd[s] * max(t - mon[SMON_T_CAL], 0.0)
    innov = np.empty(m)
    ratio = 0.0
    g2 = bank.gate[s] * bank.gate[s]
    for b in range(m):
        nu = bank.z[s, b] - zpred[b]
        innov[b] = nu
        bound = g2 * S[b, b]
        r = nu * nu / bound if bound > 0.0 else np.inf
        if r > ratio or r != r:
            ratio = r
    mon[SMON_TEST_RATIO] = ratio
    if note_gate(bank, s, ratio):
        return status | SOURCE_REJECTED
    for i in range(npts):
        for j in range(n):
            d = chi[i, j] - x[j]
            dev[i, j] = wrap_angle(d) if angle_mask[j] else d
    st, nis = ukf_correct(x, P, dev, zpred, S, zdev, wc, innov, np.empty((m, m)))
    for j in range(n):
        if angle_mask[j]:
            x[j] = wrap_angle(x[j])
    symmetrize(P)
    if st != OK:
        return status | st
    mon[SMON_N_ACCEPTED] += 1.0
    mon[SMON_NIS] = nis
    return status


@jit
def paper_update_sources(x: np.ndarray, P: np.ndarray, t: float, bank: SourceBank,
                         uc: UKFConsts, ws: UKFWorkspace) -> int:  # fmt: skip
    """Fuse every fresh sample of the bank into the paper UKF's 12-state ``(x, P)`` or, in
    accelerometer mode with the inertial formulation, its 15-state one."""
    status = OK
    aug = x.shape[0] != uc.n
    mask = uc.angle_mask[:].view(np.bool_)
    for s in range(bank.code.shape[0]):
        if bank.fresh[s]:
            bank.fresh[s] = False
            if aug:
                status |= paper_source_update(
                    x, P, t, bank, s, uc.lam_aug, uc.wm_aug[:], uc.wc_aug[:], mask,
                    ws.L_aug[:], ws.chi_aug[:], ws.dev_aug[:],
                )  # fmt: skip
            else:
                status |= paper_source_update(
                    x, P, t, bank, s, uc.lam, uc.wm[:], uc.wc[:], mask, ws.L[:], ws.chi[:],
                    ws.dev[:],
                )  # fmt: skip
    return status
