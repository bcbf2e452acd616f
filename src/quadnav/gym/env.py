"""A Gymnasium environment: fly a quadnav scenario through GNSS denial with velocity set-points.

Registered as ``quadnav/GNSSDenied-v0`` by ``import quadnav.gym``; ``docs/ecosystem.md``
describes it for users. In short:

* **Action** (``Box(-1, 1, (4,))``): the velocity set-point, east, north and up, scaled by
  ``max_speed_mps`` (horizontal) and ``max_climb_mps`` (vertical), and the yaw rate, scaled
  by ``max_yaw_rate_dps``. Underneath, the scenario's PI-D position and attitude loops follow
  a reference that moves at that velocity (:func:`~quadnav.sim.stages.agent_reference`), at
  the scenario's control rate. Each step holds the action for ``1 / action_rate_hz`` seconds
  of flight, run by one call of the simulation's own compiled loop over those physics ticks
  (:func:`quadnav.sim.loop.kernel_for`; the same function :func:`quadnav.simulate` calls once
  for the whole flight).
* **Observation** (``Box(float32, (29,))``, layout :data:`OBS_NAMES`, bounds
  :func:`observation_bounds`): what the flight
  computer knows -- the navigation estimate (position, velocity, attitude, rates), the
  mission's reference relative to the estimate and its velocity, the navigation mode, the
  receiver's satellite count, the estimator's standard deviations, the time. Never the truth.
* **Reward**: minus the true distance from the reference point (where the scenario's path
  says the vehicle should be now) [m], capped at ``distance_cap_m``, times the step's
  duration [s]: the return is minus the time integral of the tracking error [m s]. A run that
  ends early (crash, collision, divergence, loss of control, a non-finite state or estimate)
  is **terminated** with a last reward of minus the cap times the time left, so ending a run
  never pays. The reward uses the truth, as a metric does; the agent does not observe it.
* **Truncation** at the scenario's duration.
* **Seeds**: ``reset(seed=s)`` flies the scenario's random streams with seed ``s`` (the same
  as ``quadnav run --seed s``); the same seed and actions give the same trajectory bit for
  bit. ``reset()`` without a seed draws the next seed from the environment's generator.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..navigation.fused import make_fusion_workspace
from ..navigation.modes import MODE_NAMES
from ..navigation.paper_ukf import make_workspace
from ..sim.budget import check_memory
from ..sim.loop import (
    CLOCK_DONE,
    CLOCK_LOGGED,
    CLOCK_TICK,
    make_clock,
    prepare,
    ready_kernel_call,
)
from ..sim.results import EVENT_NAMES, SimulationResult
from ..sim.scenarios import Scenario, load_scenario
from ..sim.stages import STRATEGY_PAPER, make_buffers
from ..validation import ScenarioError, brief, check_seed

#: The observation's entries, in order (units in the names; positions and velocities in the
#: world frame, x east, y north, z up; attitude as ZYX Euler angles, see quadnav.frames).
OBS_NAMES = (
    "est_x_m",
    "est_y_m",
    "est_z_m",
    "est_vx_mps",
    "est_vy_mps",
    "est_vz_mps",
    "est_roll_rad",
    "est_pitch_rad",
    "est_yaw_rad",
    "est_roll_rate_radps",
    "est_pitch_rate_radps",
    "est_yaw_rate_radps",
    "ref_minus_est_x_m",
    "ref_minus_est_y_m",
    "ref_minus_est_z_m",
    "ref_vx_mps",
    "ref_vy_mps",
    "ref_vz_mps",
    "mode_gps",
    "mode_accelerometer",
    "mode_failsafe",
    "satellites",
    "std_x_m",
    "std_y_m",
    "std_z_m",
    "std_vx_mps",
    "std_vy_mps",
    "std_vz_mps",
    "time_s",
)
N_OBS = len(OBS_NAMES)
#: Standard deviation reported where the estimator gives none (raw measurements, no filter).
NO_STD = -1.0
#: Magnitude an observation is clipped to (within float32): a diverged estimate is reported as
#: it is up to this, so the space's bounds are finite and true.
OBS_LIMIT = 3e38


def observation_bounds(duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bound of each :data:`OBS_NAMES` entry, float32: the mode flags in
    [0, 1], the satellite count and the time from 0 (the time up to ``duration_s`` [s]), the
    standard deviations from :data:`NO_STD`; estimates and the reference within
    +/- :data:`OBS_LIMIT`, as nothing bounds an estimate."""
    low = np.full(N_OBS, -OBS_LIMIT)
    high = np.full(N_OBS, OBS_LIMIT)
    i = {name: j for j, name in enumerate(OBS_NAMES)}
    modes = [i["mode_gps"], i["mode_accelerometer"], i["mode_failsafe"]]
    low[modes], high[modes] = 0.0, 1.0
    low[i["satellites"]] = 0.0
    low[i["std_x_m"] : i["std_vz_mps"] + 1] = NO_STD
    low[i["time_s"]] = 0.0
    high[i["time_s"]] = np.nextafter(np.float32(duration_s), np.float32(np.inf))
    return low.astype(np.float32), high.astype(np.float32)


class GNSSDeniedEnv(gym.Env):
    """Fly a scenario with velocity set-points, observing only the navigation estimate.

    Parameters
    ----------
    scenario : str or Scenario
        A built-in scenario name, a path to a TOML file or a :class:`Scenario`: its outages,
        wind, sensors, estimator and path. Its ``physics.duration_s`` is the episode length.
    action_rate_hz : float
        Agent decisions per second of flight [Hz]; the physics rate must be a multiple of it.
    max_speed_mps, max_climb_mps : float
        Horizontal and vertical speed of a full action (+-1) [m/s].
    max_yaw_rate_dps : float
        Yaw rate of a full action [deg/s].
    max_lead_m : float
        How far the moving reference may lead the estimated position on each axis [m].
    distance_cap_m : float
        Cap on the per-step distance in the reward, and the distance charged for the time left
        when a run ends early [m].
    autopilot : bool
        The scenario's own path-following controller flies and the action is ignored: the
        baseline a learned policy is compared with, and the run is then bit for bit
        :func:`quadnav.simulate`.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str | Scenario = "fig9-multimode",
        action_rate_hz: float = 10.0,
        max_speed_mps: float = 2.0,
        max_climb_mps: float = 2.0,
        max_yaw_rate_dps: float = 45.0,
        max_lead_m: float = 5.0,
        distance_cap_m: float = 50.0,
        autopilot: bool = False,
    ) -> None:
        super().__init__()
        for name, value in (
            ("action_rate_hz", action_rate_hz),
            ("max_speed_mps", max_speed_mps),
            ("max_climb_mps", max_climb_mps),
            ("max_yaw_rate_dps", max_yaw_rate_dps),
            ("max_lead_m", max_lead_m),
            ("distance_cap_m", distance_cap_m),
        ):
            _check_number(name, value)  # a string rate was a TypeError in the arithmetic
        if not isinstance(autopilot, (bool, np.bool_)):
            raise ScenarioError("autopilot", f"must be True or False, got {brief(autopilot)}")
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        check_memory(self.scenario, result_copy=False)  # refuse what cannot fit, as simulate()
        rate = self.scenario.physics.rate_hz
        ticks = rate / action_rate_hz if action_rate_hz > 0 else math.nan
        if not (math.isfinite(ticks) and abs(ticks - round(ticks)) < 1e-9 and ticks >= 1):
            raise ScenarioError(
                "action_rate_hz", f"must divide physics.rate_hz = {rate:g}, got {action_rate_hz!r}"
            )
        for name, value in (
            ("max_speed_mps", max_speed_mps),
            ("max_climb_mps", max_climb_mps),
            ("max_yaw_rate_dps", max_yaw_rate_dps),
            ("max_lead_m", max_lead_m),
            ("distance_cap_m", distance_cap_m),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ScenarioError(name, f"must be positive, got {value!r}")
        self.ticks_per_step = int(round(ticks))
        self.step_s = self.ticks_per_step / rate
        self.scale = np.array(
            [max_speed_mps, max_speed_mps, max_climb_mps, math.radians(max_yaw_rate_dps)]
        )
        self.max_lead_m = float(max_lead_m)
        self.distance_cap_m = float(distance_cap_m)
        self.autopilot = bool(autopilot)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        # The last tick's time, as the loop computes it (k dt), bounds the observed time.
        last_tick_s = round(self.scenario.physics.duration_s * rate) * (1.0 / rate)
        low, high = observation_bounds(last_tick_s)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._run = None

    # -------------------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a run: ``seed`` seeds the flight's random streams (sensor noise, outages of
        the geometry model, wind) as ``quadnav run --seed`` does."""
        # what a run can save and replay (a seed beyond 2**63 - 1 flew and then could not)
        sim_seed = check_seed("seed", seed) if seed is not None else None
        super().reset(seed=sim_seed)
        if sim_seed is None:
            sim_seed = int(self.np_random.integers(2**31 - 1))
        pr = prepare(self.scenario, sim_seed)
        buf = make_buffers(pr.n_log)
        # The loop is made ready here (on a first run: compiled, on two cores where there are
        # two), so the first step costs what every step does.
        kernel, args, st = ready_kernel_call(
            pr, buf, make_workspace(), make_fusion_workspace(), make_clock()
        )
        if not self.autopilot:  # the reference starts where the vehicle stands
            ctl = st.ctrl[0]
            ctl["ref"][0:3] = pr.inputs.x0[0:3]
            ctl["agent"] = True
            ctl["max_lead_m"] = self.max_lead_m
        # All the loop's arguments but the last (the ticks to run), which each step gives.
        self._run = _Run(seed=sim_seed, pr=pr, buf=buf, st=st, kernel=kernel, args=args[:-1])
        return self._observation(), self._info()

    def step(self, action):
        r = self._run
        if r is None:
            raise RuntimeError("call reset() before step()")
        if r.clock[CLOCK_DONE]:
            raise RuntimeError("the episode is over: call reset()")
        a = np.clip(_action(action), -1.0, 1.0)
        r.st.ctrl[0]["cmd"][:] = np.nan_to_num(a) * self.scale
        pr, st = r.pr, r.st
        n = self.ticks_per_step
        if r.clock[CLOCK_TICK] + n == pr.rc.n_ticks:
            n += 1  # the last tick only senses and logs (t = duration): it ends the last step
        ran = r.kernel(*r.args, n)
        dt = min(ran, self.ticks_per_step) * pr.rc.dt
        reward = -min(self._distance(), self.distance_cap_m) * dt
        end = EVENT_NAMES.get(int(st.events.count[2]))
        terminated = bool(r.clock[CLOCK_DONE]) and end is not None
        truncated = bool(r.clock[CLOCK_DONE]) and end is None
        if terminated:
            left = max(0.0, self.scenario.physics.duration_s - self._time())
            reward -= self.distance_cap_m * left
        return self._observation(), float(reward), terminated, truncated, self._info()

    # -------------------------------------------------------------------- what the run is
    def _time(self) -> float:
        """Time of the state the last step ended on [s]."""
        r = self._run
        k = int(r.clock[CLOCK_TICK])
        if r.clock[CLOCK_DONE]:
            ev = r.st.events
            if ev.count[2] != 0:  # the event that ended the run is the last stored, at its time
                return float(ev.time[int(ev.count[0]) - 1])
            k -= 1  # the last tick is logged, not integrated
        return k * r.pr.rc.dt

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The scenario's path at ``t`` [s]: reference position [m] and velocity [m/s]."""
        kt, kp = self._run.pr.inputs.knot_t, self._run.pr.inputs.knot_p
        pos = np.array([np.interp(t, kt, kp[:, j]) for j in range(3)])
        i = int(np.searchsorted(kt, t, side="right")) - 1
        if 0 <= i < len(kt) - 1 and kt[i + 1] > kt[i]:
            vel = (kp[i + 1] - kp[i]) / (kt[i + 1] - kt[i])
        else:
            vel = np.zeros(3)
        return pos, vel

    def _distance(self) -> float:
        """True distance from the reference point [m] (the reward's; never observed)."""
        ref, _ = self.reference(self._time())
        d = float(np.linalg.norm(self.true_state()[0:3] - ref))
        return d if math.isfinite(d) else math.inf

    def true_state(self) -> np.ndarray:
        """(12,) the true state (quadnav.frames order), for evaluation only: not observed."""
        return self._run.st.vehicle[0]["x"].copy()

    def _observation(self) -> np.ndarray:
        r = self._run
        nav = r.st.nav[0]
        x = nav["nav"]
        t = self._time()
        ref, ref_v = self.reference(t)
        obs = np.empty(N_OBS)
        obs[0:3] = x[0:3]
        obs[3:6] = x[6:9]
        obs[6:9] = x[3:6]
        obs[9:12] = x[9:12]
        obs[12:15] = ref - x[0:3]
        obs[15:18] = ref_v
        obs[18:21] = 0.0
        obs[18 + int(nav["mode"])] = 1.0
        obs[21] = r.st.sensors[0]["sats"]
        obs[22:28] = self._stds()
        obs[28] = t
        # A diverged estimate is reported as it is, but within float32 (observation_bounds).
        obs = np.clip(np.nan_to_num(obs, nan=0.0), -OBS_LIMIT, OBS_LIMIT)
        return obs.astype(np.float32)

    def _stds(self) -> np.ndarray:
        """Position and velocity standard deviations of the estimator [m, m/s]."""
        r = self._run
        rc, nav = r.pr.rc, r.st.nav[0]
        if rc.strategy != STRATEGY_PAPER:
            from ..navigation.fused import I_POS, I_VEL

            P = nav["Pf"]
            var = np.concatenate([np.diag(P)[I_POS : I_POS + 3], np.diag(P)[I_VEL : I_VEL + 3]])
        elif rc.ukf_enabled:
            d = np.diag(nav["P"])
            var = np.concatenate([d[0:3], d[6:9]])
        else:
            return np.full(6, NO_STD)
        return np.sqrt(np.maximum(var, 0.0))

    def _info(self) -> dict[str, Any]:
        r = self._run
        end = EVENT_NAMES.get(int(r.st.events.count[2]))
        return {
            "time_s": self._time(),
            "seed": r.seed,
            "mode": MODE_NAMES[int(r.st.nav[0]["mode"])],
            "distance_m": self._distance(),
            "end_reason": end or ("completed" if r.clock[CLOCK_DONE] else None),
        }

    def result(self) -> SimulationResult:
        """The episode so far as a :class:`~quadnav.sim.results.SimulationResult` (log,
        events, metrics; ``.to_tlog()``, ``.plot()``)."""
        r = self._run
        if r is None:
            raise RuntimeError("call reset() first")
        if int(r.clock[CLOCK_LOGGED]) == 0:  # an empty log has no metrics and saves nothing
            raise RuntimeError("nothing is logged before the first step(): call step() first")
        ctl = r.st.ctrl[0]
        n_ev, n_happened, end_code = (int(c) for c in r.st.events.count)
        return SimulationResult.from_buffers(
            self.scenario,
            r.seed,
            r.buf,
            int(r.clock[CLOCK_LOGGED]),
            n_ev,
            n_happened,
            end_code,
            int(ctl["steps_saturated"]),
            int(ctl["steps"]),
        )


def _check_number(name: str, value: Any) -> None:
    """Refuse a constructor argument that is not a number, naming it (its range is checked
    where it is used)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ScenarioError(name, f"must be a number, got {brief(value)}")
    if isinstance(value, int) and abs(value) > 1e100:  # float(value) would overflow
        raise ScenarioError(name, f"must be a number of at most 1e100, got {brief(value)}")


def _action(action: Any) -> np.ndarray:
    """``action`` as the (4,) float64 set-point; any other shape (a (2, 2) array was read as
    a 4-vector) or anything not numeric is a :class:`ScenarioError` naming ``action``."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(
            "action", f"must be 4 numbers (east, north, up, yaw rate), got {brief(action)}"
        ) from None
    if a.shape != (4,):
        raise ScenarioError(
            "action", f"must have shape (4,) (east, north, up, yaw rate), got shape {a.shape}"
        )
    return a


class _Run:
    """The state of one episode (prepared inputs, state bundles, log, clock)."""

    __slots__ = ("seed", "pr", "buf", "st", "kernel", "args")

    @property
    def clock(self) -> np.ndarray:
        """The loop's ``clock`` (:func:`quadnav.sim.loop.make_clock`), in its state argument."""
        return self.args[2].clock

    def __init__(self, **kw) -> None:
        for k, v in kw.items():
            setattr(self, k, v)


def path_following_policy(env: gym.Env, obs: np.ndarray, gain_per_s: float = 0.5):
    """A baseline agent: the path's velocity plus ``gain_per_s`` [1/s] times the position
    error the observation gives (reference minus estimate), as a normalised action; the
    scenario's PI-D loops underneath follow it. It reads only the observation (and the
    environment's action scaling); ``env`` may be wrapped."""
    scale = env.unwrapped.scale
    ref_err = obs[12:15].astype(np.float64)
    ref_v = obs[15:18].astype(np.float64)
    v = ref_v + gain_per_s * ref_err
    a = np.zeros(4)
    a[0:3] = v / scale[0:3]
    return np.clip(a, -1.0, 1.0).astype(np.float32)
