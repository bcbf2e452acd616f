"""Replay a flight log through quadnav's estimators, open loop: :func:`replay`.

The estimators run on the log's own sensors: the primary IMU drives the prediction, the
receiver's fixes correct it, except inside the denial windows (``deny``), where the filter
gets no GNSS while the real fixes (or the reference track) stay as the reference its error is
measured against. Nothing of the vehicle is simulated.

Strategies (any registered estimator's name, :func:`quadnav.estimator_names`):

* ``fused-ekf``, ``fused-ukf``: the 15-state GNSS/INS filters of :mod:`quadnav.navigation.fused`,
  as the simulation flies them, with the noise figures of this IMU (:mod:`.noise`);
* ``paper-switching``: the paper's multimode navigation, GPS mode while fixes with at least
  ``min_satellites`` arrive, strapdown dead reckoning from the last fix in accelerometer mode
  (:func:`quadnav.playback.kernels.strapdown_replay`). The paper's UKF propagates the vehicle's
  dynamics driven by the thrust and torques sent to the motors; a log records motor PWM, not
  those inputs, so what is replayed is its accelerometer mode, the part a GNSS loss exercises,
  with the attitude from the vehicle's AHRS (the autopilot's ``ATT``), as the paper's filter
  takes its attitude from the gyroscope.
* a registered estimator (:func:`quadnav.register_estimator`, a user's own): called through
  the estimators' interface of :mod:`quadnav.navigation.registry` once per period, a period
  split at each fix as for the fused filters (:func:`quadnav.playback.kernels.own_replay`).
  Its ``start`` gets :func:`replay_scenario` and the start below in the common 12-state
  layout; it reports its estimate and covariance there, and nothing else (no biases, status
  bits or innovations: those columns are NaN or zero).

Start: at the first 3D fix after the IMU starts (or ``start_s``), with the position and velocity
of that fix, the attitude of the autopilot's estimate (or the reference track's; else levelled
from the accelerometer with yaw 0, and a yaw prior of pi), zero biases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..logs.flightlog import FIX_3D, FlightLog, GnssFixes, LogError
from ..navigation.fused import (
    FILTER_KINDS,
    I_ATT,
    I_BA,
    I_BG,
    I_POS,
    I_VEL,
    MON_SIZE,
    N_FUSED,
    FusionParams,
    initial_fused_state,
    kind_code,
    make_fusion_workspace,
    make_monitor,
)
from ..navigation.registry import estimator_names, get_estimator
from ..sensors import imu as imu_parts
from ..validation import ScenarioError, check_choice, check_range
from .inputs import FilterInputs, GnssNoise, build_inputs
from .kernels import fused_replay, own_replay, strapdown_replay
from .noise import FIGURES, NoiseFigures, imu_noise_from_log

#: Noise sources of :attr:`ReplayOptions.imu_noise`, besides a preset name.
NOISE_FROM_LOG = "log"
#: The IMU parts whose datasheet figures a replay can take (:mod:`quadnav.sensors.imu`).
IMU_PARTS = ("icm42688p", "mpu6000", "adis16495")
#: Seconds without a usable fix after which the paper's navigation (and the fused filters'
#: mode column) counts as dead reckoning: five fix periods of a 10 Hz receiver.
MODE_SWITCH_S = 0.5


@dataclass(frozen=True)
class ReplayOptions:
    """How a log is replayed (``quadnav replay`` options; every figure validated here).

    Parameters
    ----------
    strategies : tuple of str
        Estimation strategies: the built-ins (:data:`~quadnav.navigation.paper_ukf.STRATEGIES`)
        or registered estimators' names (:func:`quadnav.register_estimator`).
    deny : tuple of (start_s, duration_s)
        GNSS denials [s, log clock]: no fix reaches the filter inside them.
    rate_hz : float or None
        Filter rate; ``None``: the IMU's rate rounded, at most 100 Hz (PX4's EKF2 predicts
        every 10 ms).
    imu_noise : str
        ``"log"`` (from the log: :mod:`quadnav.playback.noise`) or an IMU preset name
        (:data:`quadnav.sensors.imu.IMU_PRESETS`: the datasheet's figures).
    imu_fallback : str
        The preset the ``"log"`` figures fall back to where the log cannot tell.
    gnss : GnssNoise
        How fix covariances are made (:mod:`quadnav.playback.inputs`).
    fix_rate_hz, fix_std_h_m, fix_std_v_m : float
        Where a log has a reference track but no receiver: fixes drawn from the track at this
        rate with white errors of these standard deviations (seeded by ``seed``).
    start_s : float or None
        Start of the replay [s]; default: the first 3D fix.
    end_s : float or None
        End of the replay [s]; default: the last IMU sample (a log that ends in an impact
        is better replayed to just before it).
    min_satellites : int
        ``paper-switching``'s GPS-mode threshold (the paper: 4).
    fusion : FusionParams
        Tuning of the fused filters other than the IMU's noise (the scenario's ``[fusion]``);
        its time-outs are PX4's, as in the simulation.
    seed : int
        Seed of the drawn fixes.
    """

    strategies: tuple[str, ...] = ("fused-ekf",)
    deny: tuple[tuple[float, float], ...] = ()
    rate_hz: float | None = None
    imu_noise: str = NOISE_FROM_LOG
    imu_fallback: str = "mpu6000"
    gnss: GnssNoise = field(default_factory=GnssNoise)
    fix_rate_hz: float = 5.0
    fix_std_h_m: float = 1.0
    fix_std_v_m: float = 1.5
    start_s: float | None = None
    end_s: float | None = None
    min_satellites: int = 4
    fusion: FusionParams = field(default_factory=FusionParams)
    seed: int = 0

    def __post_init__(self):
        if not self.strategies:
            raise ScenarioError("strategy", "give at least one strategy")
        names = estimator_names()
        for s in self.strategies:
            check_choice("strategy", s, names)
        if len(set(self.strategies)) != len(self.strategies):
            raise ScenarioError("strategy", f"a strategy is named twice: {self.strategies}")
        presets = IMU_PARTS
        if self.imu_noise != NOISE_FROM_LOG:
            check_choice("imu_noise", self.imu_noise, (NOISE_FROM_LOG, *presets))
        check_choice("imu_fallback", self.imu_fallback, presets)
        if self.rate_hz is not None:
            check_range("rate_hz", self.rate_hz, 1.0, 1000.0)
        check_range("fix_rate_hz", self.fix_rate_hz, 0.1, 100.0)
        check_range("fix_std_h_m", self.fix_std_h_m, 0.001, 100.0)
        check_range("fix_std_v_m", self.fix_std_v_m, 0.001, 100.0)
        wins = sorted(self.deny)
        for s, d in wins:
            check_range("deny start", s, 0.0, 1e7)
            check_range("deny duration", d, 1e-3, 1e7)
        for (s0, d0), (s1, _) in zip(wins, wins[1:], strict=False):
            if s1 < s0 + d0:
                raise ScenarioError(
                    "deny", f"windows {s0:g}:{d0:g} and {s1:g}:... overlap; give disjoint windows"
                )
        object.__setattr__(self, "deny", tuple((float(s), float(d)) for s, d in wins))


@dataclass(frozen=True, eq=False)
class StrategyTrack:
    """One strategy's estimate over the replay grid, in a common layout for every strategy.

    ``pos``, ``vel`` (N, 3) [m, m/s, ENU]; ``euler`` (N, 3) [rad] (NaN where the strategy has
    no attitude state); ``pos_cov``, ``vel_cov`` (N, 3, 3); ``euler_std`` (N, 3);
    ``accel_bias``, ``gyro_bias`` (N, 3) and their std (NaN where not estimated);
    ``position_valid`` (N,) bool; ``status`` (N,) int bits; ``mode`` (N,) 0 GNSS, 1 dead
    reckoning. Per fix: ``fix_nis``, ``fix_dof``, ``fix_status``, ``fix_innov`` (M, 6).
    """

    strategy: str
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    pos_cov: np.ndarray
    vel_cov: np.ndarray
    euler_std: np.ndarray
    accel_bias: np.ndarray
    accel_bias_std: np.ndarray
    gyro_bias: np.ndarray
    gyro_bias_std: np.ndarray
    position_valid: np.ndarray
    status: np.ndarray
    mode: np.ndarray
    fix_nis: np.ndarray
    fix_dof: np.ndarray
    fix_status: np.ndarray
    fix_innov: np.ndarray
    seconds: float = math.nan
    #: The estimator's own posteriors on the grid (its state, covariance and, for the fused
    #: filters, monitor), from which a denial sweep restarts (:mod:`quadnav.playback.sweep`).
    raw: tuple = ()


# ------------------------------------------------------------------------------ set-up
def default_rate_hz(log: FlightLog) -> float:
    """The IMU's rate rounded to a whole Hz, at most 100 Hz."""
    return float(min(100.0, max(1.0, round(log.primary_imu.rate_hz))))


def with_synthetic_gnss(log: FlightLog, opts: ReplayOptions) -> FlightLog:
    """A log with no receiver but a reference track gets fixes drawn from the track:
    ``opts.fix_rate_hz``, white errors of ``fix_std_h_m`` / ``fix_std_v_m``, velocity from
    the track where it has one; ``metadata["gnss_synthetic"]`` says so."""
    if log.gnss is not None:
        return log
    ref = log.reference
    if ref is None:
        raise LogError(
            f"log {log.path!r} has neither GNSS fixes nor a reference track; give one with --truth"
        )
    t0, t1 = float(ref.time_s[0]), float(ref.time_s[-1])
    t = np.arange(t0, t1 + 1e-9, 1.0 / opts.fix_rate_hz)
    pos = np.stack([np.interp(t, ref.time_s, ref.pos_world_m[:, j]) for j in range(3)], axis=1)
    rng = np.random.default_rng(np.random.SeedSequence([opts.seed, 0x6E55]))
    pos = pos + rng.standard_normal((t.size, 3)) * [
        opts.fix_std_h_m,
        opts.fix_std_h_m,
        opts.fix_std_v_m,
    ]
    vel = np.stack([np.interp(t, ref.time_s, ref.vel_world_mps[:, j]) for j in range(3)], axis=1)
    n = t.size
    nan = np.full(n, np.nan)
    fixes = GnssFixes(
        time_s=t,
        pos_world_m=pos,
        lla=np.full((n, 3), np.nan),
        vel_world_mps=vel,
        fix_type=np.full(n, float(FIX_3D)),
        num_sats=np.full(n, 12.0),
        hdop=nan,
        vdop=nan,
        eph_m=np.full(n, opts.fix_std_h_m),
        epv_m=np.full(n, opts.fix_std_v_m),
        speed_accuracy_mps=np.full(n, opts.gnss.velocity_std_mps),
        name="synthetic",
    )
    meta = dict(log.metadata, gnss_synthetic=True)
    return replace(log, gnss=fixes, metadata=meta, gnss_delay_s=0.0)


def start_time(log: FlightLog, opts: ReplayOptions) -> float:
    """The replay's start: ``opts.start_s`` or the first usable 3D fix (valid time)."""
    g = log.gnss
    t_imu0 = float(log.primary_imu.time_s[0])
    if opts.start_s is not None:
        if not t_imu0 <= opts.start_s < float(log.primary_imu.time_s[-1]):
            raise ScenarioError(
                "start",
                f"must be inside the log's IMU record ({t_imu0:g} to "
                f"{float(log.primary_imu.time_s[-1]):g} s), got {opts.start_s:g}",
            )
        return float(opts.start_s)
    ok = (g.fix_type >= FIX_3D) & np.isfinite(g.pos_world_m).all(axis=1)
    ok &= g.time_s - log.gnss_delay_s > t_imu0
    if not ok.any():
        raise LogError(f"log {log.path!r} has no 3D GNSS fix inside its IMU record")
    return float(g.time_s[np.argmax(ok)] - log.gnss_delay_s)


def _interp_track(track, t: float, which: str):
    if track is None:
        return None
    a = getattr(track, which)
    if not np.isfinite(a).any():
        return None
    ok = np.isfinite(a).all(axis=1)
    ts, a = track.time_s[ok], a[ok]
    if which == "euler_rad":
        a = np.unwrap(a, axis=0)
    out = np.array([np.interp(t, ts, a[:, j]) for j in range(3)])
    return out


def initial_attitude(log: FlightLog, t: float) -> tuple[np.ndarray, float]:
    """Attitude at ``t`` [rad] and the yaw prior's std [rad]: the autopilot's attitude, the
    estimate's or the reference's; else levelled from the mean specific force over the first
    second with yaw 0 (std pi)."""
    for track in (log.attitude, log.estimate, log.reference):
        e = _interp_track(track, t, "euler_rad")
        if e is not None:
            return e, 0.05
    imu = log.primary_imu
    sel = (imu.time_s >= t) & (imu.time_s < t + 1.0)
    f = imu.accel_body_mps2[sel].mean(axis=0) if sel.any() else imu.accel_body_mps2[0]
    roll = math.atan2(f[1], f[2])
    pitch = math.atan2(-f[0], math.hypot(f[1], f[2]))
    return np.array([roll, pitch, 0.0]), math.pi


def attitude_on_grid(log: FlightLog, time_s: np.ndarray) -> np.ndarray | None:
    """The AHRS attitude (the autopilot's ``attitude``, else its estimate's, else the
    reference's) on the grid (N, 3) [rad], yaw unwrapped before interpolation."""
    for track in (log.attitude, log.estimate, log.reference):
        if track is None or not np.isfinite(track.euler_rad).any():
            continue
        ok = np.isfinite(track.euler_rad).all(axis=1)
        e = np.unwrap(track.euler_rad[ok], axis=0)
        return np.stack([np.interp(time_s, track.time_s[ok], e[:, j]) for j in range(3)], axis=1)
    return None


def imu_noise(log: FlightLog, opts: ReplayOptions) -> NoiseFigures:
    """The IMU figures the filters are given (:mod:`.noise`), with their sources."""
    if opts.imu_noise == NOISE_FROM_LOG:
        fb = _preset_noise(opts.imu_fallback)
        return imu_noise_from_log(
            log.primary_imu, fb, opts.imu_fallback, log.attitude, log.gnss, log.gnss_delay_s
        )
    fb = _preset_noise(opts.imu_noise)
    src = dict.fromkeys(FIGURES, f"preset:{opts.imu_noise}")
    return NoiseFigures(
        fb.accel_noise_density,
        fb.gyro_noise_density,
        fb.accel_bias_random_walk,
        fb.gyro_bias_random_walk,
        max(fb.initial_accel_bias_std_mps2),
        max(fb.initial_gyro_bias_std_radps),
        src,
        {},
    )


def _preset_noise(name: str):
    from ..navigation.fused import imu_sensor_noise

    return imu_sensor_noise(getattr(imu_parts, name)().consts())


# ---------------------------------------------------------------------------- the runs
@dataclass(frozen=True, eq=False)
class Prepared:
    """A log made ready for its strategies: inputs, noise, the start state, and the mask of
    fixes the filters may use (False inside the denials)."""

    log: FlightLog
    opts: ReplayOptions
    inputs: FilterInputs
    noise: NoiseFigures
    euler0: np.ndarray
    yaw_std0: float
    ahrs: np.ndarray | None
    fix_denied: np.ndarray


def prepare(log: FlightLog, opts: ReplayOptions) -> Prepared:
    """Inputs, noise figures and the start of a replay of ``log`` (checks the denials fit)."""
    log = with_synthetic_gnss(log, opts)
    t0 = start_time(log, opts)
    t_end = float(log.primary_imu.time_s[-1])
    if opts.end_s is not None:
        if not t0 < opts.end_s <= t_end:
            raise ScenarioError(
                "end",
                f"must be after the replay's start ({t0:.1f} s) and within the log "
                f"(to {t_end:.1f} s), got {opts.end_s:g}",
            )
        t_end = float(opts.end_s)
    for s, d in opts.deny:
        if s < t0 or s + d > t_end:
            raise ScenarioError(
                "deny",
                f"window {s:g}:{d:g} is outside the replayed part of the log "
                f"({t0:.1f} to {t_end:.1f} s)",
            )
    rate = opts.rate_hz or default_rate_hz(log)
    inp = build_inputs(log, t0, t_end, rate, opts.gnss)
    denied = deny_mask(inp.fix_time_s, opts.deny)
    e0, ystd = initial_attitude(log, t0)
    return Prepared(
        log, opts, inp, imu_noise(log, opts), e0, ystd, attitude_on_grid(log, inp.time_s), denied
    )


def deny_mask(t: np.ndarray, deny) -> np.ndarray:
    """True for the times inside any window ``(start, duration)``."""
    out = np.zeros(t.shape, dtype=bool)
    for s, d in deny:
        out |= (t >= s) & (t < s + d)
    return out


def fix_use(pr: Prepared, denied: np.ndarray) -> np.ndarray:
    """The ``fix_use`` bits of every fix: 1 position, 2 velocity, 0 when denied or unusable."""
    inp = pr.inputs
    use = np.where(inp.fix_usable, 1, 0) | np.where(inp.fix_usable & inp.fix_has_vel, 2, 0)
    return np.ascontiguousarray(np.where(denied, 0, use).astype(np.int64))


def first_fix(pr: Prepared) -> int:
    inp = pr.inputs
    ok = np.flatnonzero(inp.fix_usable)
    return int(ok[0]) if ok.size else 0


def fused_start(pr: Prepared):
    """``(x0, P0, fusion consts)`` of the fused filters at the replay's start."""
    inp = pr.inputs
    j = first_fix(pr)
    vel = inp.fix_vel[j] if inp.fix_has_vel[j] else np.zeros(3)
    x0 = initial_fused_state(inp.fix_pos[j], vel, pr.euler0)
    sensor = pr.noise.fused()
    params = replace(pr.opts.fusion, rate_hz=1.0 / inp.dt_s)
    P0 = params.initial_covariance(sensor)
    P0[I_POS : I_POS + 3, I_POS : I_POS + 3] = inp.fix_pcov[j]
    if inp.fix_has_vel[j]:
        P0[I_VEL : I_VEL + 3, I_VEL : I_VEL + 3] = inp.fix_vcov[j]
    else:
        P0[I_VEL : I_VEL + 3, I_VEL : I_VEL + 3] = np.eye(3) * 1.0
    P0[I_ATT + 2, I_ATT + 2] = max(P0[I_ATT + 2, I_ATT + 2], pr.yaw_std0**2)
    return x0, P0, params.consts(sensor)


class Buffers:
    """The arrays one replay kernel call writes: per filter period the state, covariance,
    monitor, status and navigation mode; per fix its NIS, degrees of freedom, status and
    innovation. Allocated once per strategy; a cut writes only the rows it runs."""

    def __init__(self, pr: Prepared, fused: bool):
        n, m = pr.inputs.time_s.size, pr.inputs.fix_time_s.size
        k = N_FUSED if fused else 9
        self.x, self.P = np.empty((n, k)), np.empty((n, k, k))
        self.mon = np.empty((n, MON_SIZE))
        self.st = np.zeros(n, dtype=np.int64)
        self.mode = np.zeros(n, dtype=np.int64)
        self.nis, self.dof = np.full(m, np.nan), np.zeros(m, dtype=np.int64)
        self.fst, self.innov = np.zeros(m, dtype=np.int64), np.full((m, 6), np.nan)


def call_fused(pr: Prepared, kind: str, x, P, mon, k0: int, k1: int, use, fc, ws, out: Buffers):
    """Run a fused filter from the state ``x, P, mon`` over periods ``k0 .. k1 - 1`` of the
    replay (:func:`quadnav.playback.kernels.fused_replay`), fixes flagged by ``use``."""
    inp = pr.inputs
    fused_replay(
        kind_code(kind), x, P, mon, k0, k1, 0, inp.dt_s, inp.f_body, inp.omega_body,
        inp.fix_period, inp.fix_offset, inp.fix_pos, inp.fix_pcov, inp.fix_vel, inp.fix_vcov,
        use, fc, ws, out.x, out.P, out.mon, out.st, out.nis, out.dof, out.fst, out.innov,
    )  # fmt: skip


def call_strapdown(pr: Prepared, x, P, k0: int, k1: int, use, out: Buffers):
    """Run the paper's multimode navigation from ``x, P`` over periods ``k0 .. k1 - 1``
    (:func:`quadnav.playback.kernels.strapdown_replay`), fixes flagged by ``use``."""
    inp = pr.inputs
    strapdown_replay(
        x, P, k0, k1, 0, inp.dt_s, inp.f_body, np.ascontiguousarray(pr.ahrs),
        inp.fix_period, inp.fix_offset, inp.fix_pos, inp.fix_pcov, inp.fix_vel, inp.fix_vcov,
        use, inp.fix_sats, pr.opts.min_satellites, MODE_SWITCH_S,
        pr.noise.accel_noise_density**2, pr.opts.fusion.gravity_mps2, out.x, out.P, out.mode,
    )  # fmt: skip


def run_fused(pr: Prepared, kind: str, denied: np.ndarray | None = None) -> StrategyTrack:
    """The whole replay of one fused filter as a :class:`StrategyTrack`."""
    import time

    denied = pr.fix_denied if denied is None else denied
    x, P, fc = fused_start(pr)
    out = Buffers(pr, fused=True)
    t0 = time.perf_counter()
    call_fused(pr, kind, x, P, make_monitor(), 0, out.x.shape[0], fix_use(pr, denied), fc,
               make_fusion_workspace(), out)  # fmt: skip
    secs = time.perf_counter() - t0
    track = fused_track(kind, out.x, out.P, out.mon, out.st, out.nis, out.dof, out.fst,
                        out.innov, secs)  # fmt: skip
    return replace(track, raw=(out.x, out.P, out.mon, fc))


def fused_track(kind, out_x, out_P, out_mon, out_st, nis, dof, fst, innov, secs=math.nan):
    """A fused filter's logged posteriors as a :class:`StrategyTrack`."""
    from ..navigation.fused import MON_POS_VALID, MON_T_SINCE_POS_S

    sd = np.sqrt(np.maximum(np.diagonal(out_P, axis1=1, axis2=2), 0.0))
    return StrategyTrack(
        strategy=kind,
        pos=out_x[:, I_POS : I_POS + 3],
        vel=out_x[:, I_VEL : I_VEL + 3],
        euler=out_x[:, I_ATT : I_ATT + 3],
        pos_cov=out_P[:, I_POS : I_POS + 3, I_POS : I_POS + 3].copy(),
        vel_cov=out_P[:, I_VEL : I_VEL + 3, I_VEL : I_VEL + 3].copy(),
        euler_std=sd[:, I_ATT : I_ATT + 3],
        accel_bias=out_x[:, I_BA : I_BA + 3],
        accel_bias_std=sd[:, I_BA : I_BA + 3],
        gyro_bias=out_x[:, I_BG : I_BG + 3],
        gyro_bias_std=sd[:, I_BG : I_BG + 3],
        position_valid=out_mon[:, MON_POS_VALID] != 0.0,
        status=out_st,
        mode=(out_mon[:, MON_T_SINCE_POS_S] > MODE_SWITCH_S).astype(np.int64),
        fix_nis=nis,
        fix_dof=dof,
        fix_status=fst,
        fix_innov=innov,
        seconds=secs,
    )


def run_paper(pr: Prepared, denied: np.ndarray | None = None) -> StrategyTrack:
    """The paper's multimode navigation (module docstring) over the whole replay."""
    import time

    inp = pr.inputs
    denied = pr.fix_denied if denied is None else denied
    if pr.ahrs is None:
        raise LogError(
            f"log {pr.log.path!r} has no attitude (autopilot AHRS or reference): "
            "paper-switching needs one; use a fused strategy"
        )
    n = inp.time_s.size
    j = first_fix(pr)
    x = np.zeros(9)
    x[:3] = inp.fix_pos[j]
    x[3:6] = inp.fix_vel[j] if inp.fix_has_vel[j] else 0.0
    P = np.zeros((9, 9))
    P[:3, :3] = inp.fix_pcov[j]
    P[3:6, 3:6] = inp.fix_vcov[j] if inp.fix_has_vel[j] else np.eye(3)
    P[6:, 6:] = np.eye(3) * pr.noise.initial_accel_bias_std_mps2**2
    out = Buffers(pr, fused=False)
    t0 = time.perf_counter()
    call_strapdown(pr, x, P, 0, n, fix_use(pr, denied), out)
    secs = time.perf_counter() - t0
    return replace(paper_track(pr, out.x, out.P, out.mode, secs), raw=(out.x, out.P))


def paper_track(pr: Prepared, out_x, out_P, mode, secs=math.nan) -> StrategyTrack:
    n, m = out_x.shape[0], pr.inputs.fix_time_s.size
    nan3 = np.full((n, 3), np.nan)
    sd = np.sqrt(np.maximum(np.diagonal(out_P, axis1=1, axis2=2), 0.0))
    return StrategyTrack(
        strategy="paper-switching",
        pos=out_x[:, :3],
        vel=out_x[:, 3:6],
        euler=pr.ahrs,
        pos_cov=out_P[:, :3, :3].copy(),
        vel_cov=out_P[:, 3:6, 3:6].copy(),
        euler_std=nan3,
        accel_bias=out_x[:, 6:9],
        accel_bias_std=sd[:, 6:9],
        gyro_bias=nan3,
        gyro_bias_std=nan3,
        position_valid=np.ones(n, dtype=bool),
        status=np.zeros(n, dtype=np.int64),
        mode=mode,
        fix_nis=np.full(m, np.nan),
        fix_dof=np.zeros(m, dtype=np.int64),
        fix_status=np.zeros(m, dtype=np.int64),
        fix_innov=np.full((m, 6), np.nan),
        seconds=secs,
    )


def replay_scenario(pr: Prepared):
    """The scenario a registered estimator's ``start`` gets in a replay: the default one with
    ``imu.preset`` the part the replay's noise figures come from (``imu_noise``, or its
    fallback where they are measured in the log) and ``[fusion]`` the replay's, its rate the
    replay's and every noise figure filled in with what the fused filters use here (measured
    in the log, a preset's, or the user's). So a ``start`` that reads
    ``scenario.fusion.accel_noise_density`` (and the others) gets this IMU's figures; the
    vehicle, path and other sensors are the defaults' and say nothing about the log."""
    from ..sensors.basic import IMUParams
    from ..sim.scenarios import RATED_SECTIONS, Scenario

    f, nz = pr.opts.fusion, pr.noise
    filled = {
        name: getattr(f, name) if getattr(f, name) is not None else float(getattr(nz, name))
        for name in (
            "accel_noise_density", "gyro_noise_density", "accel_bias_random_walk",
            "gyro_bias_random_walk", "initial_accel_bias_std_mps2",
            "initial_gyro_bias_std_radps",
        )
    }  # fmt: skip
    rate = 1.0 / pr.inputs.dt_s
    part = pr.opts.imu_fallback if pr.opts.imu_noise == NOISE_FROM_LOG else pr.opts.imu_noise
    base = Scenario()
    sections = {"imu": IMUParams(preset=part)}
    ratio = base.physics.rate_hz / rate
    if abs(ratio - round(ratio)) > 1e-9:
        # A replay rate that does not divide the default physics rate: every rate at it.
        sections = {name: replace(getattr(base, name), rate_hz=rate) for name in RATED_SECTIONS}
        sections["physics"] = replace(base.physics, rate_hz=rate)
        sections["imu"] = IMUParams(preset=part, rate_hz=rate)
    sections["fusion"] = replace(f, rate_hz=rate, **filled)
    return replace(base, **sections)


def own_start(pr: Prepared, name: str) -> tuple:
    """A registered estimator's ``(consts, x, P)`` at the replay's start (its ``start``, given
    :func:`replay_scenario` and the start state in the common 12-state layout: the first fix's
    position and velocity (zero without one), the start attitude, zero rates)."""
    from ..sim.loop import own_estimator_start

    inp = pr.inputs
    j = first_fix(pr)
    x0 = np.zeros(12)
    x0[0:3] = inp.fix_pos[j]
    x0[3:6] = pr.euler0
    x0[6:9] = inp.fix_vel[j] if inp.fix_has_vel[j] else 0.0
    return own_estimator_start(replay_scenario(pr), get_estimator(name), x0)


def imu_samples_per_period(pr: Prepared) -> float:
    """The primary IMU's samples in one filter period (its median interval), at least 1."""
    t = np.asarray(pr.log.primary_imu.time_s, dtype=float)
    step = float(np.median(np.diff(t))) if t.size > 1 else pr.inputs.dt_s
    return max(1.0, float(round(pr.inputs.dt_s / step))) if step > 0 else 1.0


def call_own(pr: Prepared, name: str, start: tuple, k0: int, k1: int, use, nav, cov):
    """Run registered estimator ``name`` from ``start = (consts, x, P)`` (copied) over periods
    ``k0 .. k1 - 1`` (:func:`quadnav.playback.kernels.own_replay`); returns the logged
    estimates (N, 12) and covariances (N, 12, 12), NaN outside the periods run."""
    inp = pr.inputs
    consts, x, P = start
    n = inp.time_s.size
    out_nav, out_cov = np.full((n, 12), np.nan), np.full((n, 12, 12), np.nan)
    fixes = (inp.fix_period, inp.fix_offset, inp.fix_pos, inp.fix_pcov, inp.fix_vel,
             inp.fix_vcov, inp.fix_sats.astype(np.float64))  # fmt: skip
    own_replay(
        get_estimator(name).step, consts, x.copy(), P.copy(), k0, k1, inp.time_s, inp.dt_s,
        imu_samples_per_period(pr), inp.f_body, inp.omega_body, fixes, use, nav, cov, out_nav,
        out_cov,
    )  # fmt: skip
    return out_nav, out_cov


def run_own(pr: Prepared, name: str, denied: np.ndarray | None = None) -> StrategyTrack:
    """A registered estimator over the whole replay (module docstring)."""
    import time

    denied = pr.fix_denied if denied is None else denied
    start = own_start(pr, name)
    use = fix_use(pr, denied)
    t0 = time.perf_counter()
    out_nav, out_cov = call_own(pr, name, start, 0, pr.inputs.time_s.size, use,
                                np.zeros(12), np.zeros((12, 12)))  # fmt: skip
    secs = time.perf_counter() - t0
    return replace(own_track(pr, name, out_nav, out_cov, use, secs), raw=start)


def own_track(pr: Prepared, name: str, nav, cov, use, secs=math.nan) -> StrategyTrack:
    """A registered estimator's logged estimates as a :class:`StrategyTrack`: what it reports
    (estimate and covariance), NaN for what the interface does not carry (biases); its mode
    is dead reckoning once the last fix handed to it (or the start) is :data:`MODE_SWITCH_S`
    old, as the fused filters' is."""
    inp = pr.inputs
    n, m = inp.time_s.size, inp.fix_time_s.size
    nan3 = np.full((n, 3), np.nan)
    var = np.diagonal(cov, axis1=1, axis2=2)
    handed = inp.fix_time_s[use != 0]
    i = np.searchsorted(handed, inp.time_s, side="right") - 1
    last = np.where(i >= 0, handed[np.maximum(i, 0)], inp.t0_s)  # the start counts as one
    return StrategyTrack(
        strategy=name,
        pos=nav[:, 0:3],
        vel=nav[:, 6:9],
        euler=nav[:, 3:6],
        pos_cov=cov[:, 0:3, 0:3].copy(),
        vel_cov=cov[:, 6:9, 6:9].copy(),
        euler_std=np.sqrt(np.where(var[:, 3:6] >= 0.0, var[:, 3:6], np.nan)),
        accel_bias=nan3,
        accel_bias_std=nan3,
        gyro_bias=nan3,
        gyro_bias_std=nan3,
        position_valid=np.isfinite(nav[:, 0:3]).all(axis=1),
        status=np.zeros(n, dtype=np.int64),
        mode=(inp.time_s - last > MODE_SWITCH_S).astype(np.int64),
        fix_nis=np.full(m, np.nan),
        fix_dof=np.zeros(m, dtype=np.int64),
        fix_status=np.zeros(m, dtype=np.int64),
        fix_innov=np.full((m, 6), np.nan),
        seconds=secs,
    )


def run_strategy(pr: Prepared, strategy: str, denied=None) -> StrategyTrack:
    if strategy in FILTER_KINDS:
        return run_fused(pr, strategy, denied)
    if strategy == "paper-switching":
        return run_paper(pr, denied)
    return run_own(pr, strategy, denied)
