"""What a replay measures against the real flight: drift at the end of each denial, the
filter's GNSS innovations against chi-square bounds, NEES against a reference track, and the
difference from the autopilot's own estimate.

**The reference.** Where the log has an independent reference track (an RTK ground truth),
errors are taken against it, interpolated to the filter's times, with its own variance
(``pos_std_m``). Otherwise against the log's real GNSS fixes that the denial hid from the
filter, with each fix's covariance (:mod:`.inputs`): a 1-2 m receiver error is then part of
every "error", and the NEES ``e^T (P + R_ref)^-1 e`` counts it, so a consistent filter still
has NEES ~ 3 (Bar-Shalom, Li and Kirubarajan, 2001, sec. 5.4, with the reference's error
independent of the filter's).

**Consistency figures.** For ``n`` samples of a chi-square(``d``) statistic, the two-sided 95 %
band of one sample is ``[chi2_0.025(d), chi2_0.975(d)]``; a consistent filter has 95 % of its
samples inside. End-of-denial NEES of overlapping denials are not independent, so their pass
fraction is reported, not a test of their mean.
"""

from __future__ import annotations

import math

import numpy as np

from .engine import Prepared, StrategyTrack

#: Two-sided band of a single chi-square sample.
BAND = 0.95


def chi2_band(dof: int | np.ndarray, level: float = BAND) -> tuple:
    """``(lower, upper)`` quantiles of chi-square(``dof``) for a two-sided ``level``."""
    from scipy.special import chdtri

    a = (1.0 - level) / 2.0
    return chdtri(dof, 1.0 - a), chdtri(dof, a)


def reference_at(pr: Prepared, t: np.ndarray):
    """Reference positions at times ``t`` (K, 3), their covariances (K, 3, 3) and the name of
    the reference; NaN where it has none within a fix interval."""
    ref = pr.log.reference
    k = t.size
    if ref is not None and np.isfinite(ref.pos_world_m).any():
        ok = np.isfinite(ref.pos_world_m).all(axis=1)
        rt, rp = ref.time_s[ok], ref.pos_world_m[ok]
        pos = np.stack(
            [np.interp(t, rt, rp[:, j], left=np.nan, right=np.nan) for j in range(3)], axis=1
        )
        std = ref.pos_std_m[ok]
        std = np.where(np.isfinite(std), std, 0.0)
        s = np.stack([np.interp(t, rt, std[:, j]) for j in range(3)], axis=1)
        cov = np.zeros((k, 3, 3))
        for j in range(3):
            cov[:, j, j] = s[:, j] ** 2
        return pos, cov, ref.name
    inp = pr.inputs
    j = np.searchsorted(inp.fix_time_s, t)
    j = np.clip(j, 1, inp.fix_time_s.size - 1)
    jl = np.where(np.abs(inp.fix_time_s[j - 1] - t) <= np.abs(inp.fix_time_s[j] - t), j - 1, j)
    far = np.abs(inp.fix_time_s[jl] - t) > 0.5
    pos = inp.fix_pos[jl].copy()
    pos[far | ~inp.fix_usable[jl]] = np.nan
    return pos, inp.fix_pcov[jl], "GNSS"


def at_times(track_t: np.ndarray, a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rows of ``a`` (logged on the grid ``track_t``) at the last grid time <= each ``t``."""
    k = np.clip(np.searchsorted(track_t, t, side="right") - 1, 0, track_t.size - 1)
    return a[k]


def denial_errors(pr: Prepared, tr: StrategyTrack, deny) -> list[dict]:
    """Per denial window: horizontal and vertical error at its end (the last filter period
    before it, against a reference track; at the last fix it hid, against GNSS),
    the filter's 1-sigma there (with the reference's), the NEES of position (3 dof) and of
    the horizontal position (2 dof), and the largest horizontal error inside it."""
    inp = pr.inputs
    out = []
    for s, d in deny:
        # the last period that ends before the cut does: the fix at its end (not denied) is
        # fused in the period that ends there, and would hide the drift
        k = max(int(np.searchsorted(inp.time_s, s + d, side="left")) - 1, 0)
        t_end = inp.time_s[k : k + 1]
        if pr.log.reference is None:
            # the last real fix hidden by the denial is the reference of its end
            inside = np.flatnonzero(
                (inp.fix_time_s >= s) & (inp.fix_time_s < s + d) & inp.fix_usable
            )
            if inside.size:
                t_end = inp.fix_time_s[inside[-1:]]
        rp, rc, _ = reference_at(pr, t_end)
        p = at_times(inp.time_s, tr.pos, t_end)
        P = at_times(inp.time_s, tr.pos_cov, t_end)
        e = (p - rp)[0]
        C = (P + rc)[0]
        row = {
            "start_s": float(s),
            "duration_s": float(d),
            "t_ref_s": float(t_end[0]),
            "horizontal_error_m": float(math.hypot(e[0], e[1])),
            "vertical_error_m": float(abs(e[2])),
            "sigma_h_m": float(math.sqrt(max(C[0, 0] + C[1, 1], 0.0) / 2.0)),
            "sigma_v_m": float(math.sqrt(max(C[2, 2], 0.0))),
            "nees_pos": _nees(e, C),
            "nees_h": _nees(e[:2], C[:2, :2]),
            # None where the estimator claims no covariance (a registered one may not)
            "within_3sigma_h": bool(
                abs(e[0]) <= 3 * math.sqrt(C[0, 0]) and abs(e[1]) <= 3 * math.sqrt(C[1, 1])
            )
            if np.isfinite(C[:2, :2]).all()
            else None,
        }
        sel = (inp.time_s >= s) & (inp.time_s <= s + d)
        rp_in, _, _ = reference_at(pr, inp.time_s[sel])
        eh = np.hypot(*(tr.pos[sel] - rp_in)[:, :2].T)
        row["max_horizontal_error_m"] = float(np.nanmax(eh)) if np.isfinite(eh).any() else math.nan
        out.append(row)
    return out


def _nees(e: np.ndarray, C: np.ndarray) -> float:
    if not np.isfinite(e).all() or not np.isfinite(C).all():
        return math.nan
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return math.nan
    y = np.linalg.solve(L, e)
    return float(y @ y)


def nis_summary(pr: Prepared, tr: StrategyTrack, t_range=None) -> dict:
    """The GNSS innovations' NIS against chi-square bounds, over the fixes fused (outside the
    denials, within ``t_range`` if given): mean NIS per degree of freedom (1 for a consistent
    filter), the fraction inside the two-sided 95 % band of each fix's dof, and above it."""
    inp = pr.inputs
    ok = np.isfinite(tr.fix_nis) & (tr.fix_dof > 0)
    if t_range is not None:
        ok &= (inp.fix_time_s >= t_range[0]) & (inp.fix_time_s <= t_range[1])
    n = int(ok.sum())
    if n == 0:
        return {"fixes": 0}
    nis, dof = tr.fix_nis[ok], tr.fix_dof[ok]
    lo, hi = chi2_band(dof)
    return {
        "fixes": n,
        "mean_nis_per_dof": float(np.mean(nis / dof)),
        "median_nis_per_dof": float(np.median(nis / dof)),
        "inside_95_band": float(np.mean((nis >= lo) & (nis <= hi))),
        "above_95_band": float(np.mean(nis > hi)),
        "dof": sorted({int(v) for v in dof}),
    }


def autopilot_difference(pr: Prepared, tr: StrategyTrack) -> dict:
    """RMS difference from the autopilot's own estimate (the log's ``estimate``) with GNSS on:
    outside the denials, and only while the strategy is in its GNSS mode (the last position
    fix fused at most 0.5 s ago), so that the drift of a denial and its recovery are not
    counted: horizontal and vertical position [m], velocity [m/s], attitude [deg]."""
    est = pr.log.estimate
    if est is None:
        return {}
    inp = pr.inputs
    t = inp.time_s
    keep = ~_in_windows(t, pr.opts.deny) & (tr.mode == 0)
    out = {"samples": int(keep.sum())}
    for name, mine, theirs in (
        ("pos", tr.pos, est.pos_world_m),
        ("vel", tr.vel, est.vel_world_mps),
        ("att", tr.euler, est.euler_rad),
    ):
        ok = np.isfinite(theirs).all(axis=1)
        if ok.sum() < 2 or not np.isfinite(mine).any():
            continue
        src = np.unwrap(theirs[ok], axis=0) if name == "att" else theirs[ok]
        lo, hi = est.time_s[ok][0], est.time_s[ok][-1]
        sel = keep & (t >= lo) & (t <= hi)
        other = np.stack([np.interp(t[sel], est.time_s[ok], src[:, j]) for j in range(3)], axis=1)
        d = mine[sel] - other
        if name == "att":
            d = np.degrees(np.mod(d + math.pi, 2 * math.pi) - math.pi)
            out["att_rms_deg"] = [float(v) for v in np.sqrt(np.nanmean(d * d, axis=0))]
            continue
        unit = "m" if name == "pos" else "mps"
        out[f"{name}_h_rms_{unit}"] = float(np.sqrt(np.nanmean(d[:, 0] ** 2 + d[:, 1] ** 2)))
        out[f"{name}_v_rms_{unit}"] = float(np.sqrt(np.nanmean(d[:, 2] ** 2)))
    return out


def _in_windows(t, deny):
    out = np.zeros(t.shape, dtype=bool)
    for s, d in deny:
        out |= (t >= s) & (t < s + d)
    return out


def claimed_fraction(flags) -> float:
    """The fraction of true among the flags that are not None (the cuts where the estimator
    claims a covariance); NaN when none is."""
    known = [bool(f) for f in flags if f is not None]
    return float(np.mean(known)) if known else math.nan


def strategy_metrics(pr: Prepared, tr: StrategyTrack) -> dict:
    """Every metric of one strategy's replay (module docstring)."""
    den = denial_errors(pr, tr, pr.opts.deny)
    m = {
        "denials": den,
        "gnss_nis": nis_summary(pr, tr),
        "autopilot_difference": autopilot_difference(pr, tr),
        "estimator_seconds": tr.seconds,
        "fixes_rejected": int(np.count_nonzero(tr.fix_status & (4 | 8))),
        "position_resets": int(np.count_nonzero(tr.fix_status & 16)),
        "time_position_invalid_s": float(np.count_nonzero(~tr.position_valid) * pr.inputs.dt_s),
    }
    if den:
        m["horizontal_error_end_m"] = [r["horizontal_error_m"] for r in den]
        m["within_3sigma_h_fraction"] = claimed_fraction([r["within_3sigma_h"] for r in den])
    return m
