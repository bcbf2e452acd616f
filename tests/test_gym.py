"""The Gymnasium environment: Gymnasium's own checker, seeded resets, no truth in the
observation, and a path-following baseline that beats a random policy."""

from __future__ import annotations

import numba
import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import quadnav.gym  # noqa: E402, F401
from quadnav.gym import ENV_ID, path_following_policy  # noqa: E402
from quadnav.gym.env import OBS_NAMES, GNSSDeniedEnv  # noqa: E402
from quadnav.sim.scenarios import load_scenario  # noqa: E402

#: 40 s flights; fig9's outage moved from 70 s to 20 s to fall inside them.
SHORT = {"physics.duration_s": 40.0}


def short(name: str, **extra):
    if name == "fig9-multimode":
        extra = {"gps.denial.start_s": 20.0, **extra}
    return load_scenario(name).with_overrides({**SHORT, **extra})


def fly(env, policy, seed: int, n_max: int = 10**6):
    """(observations, rewards, last info) of one episode; every observation is in the space."""
    obs, info = env.reset(seed=seed)
    observations, rewards = [obs], []
    for _ in range(n_max):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert env.observation_space.contains(obs), obs
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), info


def test_registered_and_validated():
    assert ENV_ID in gym.registry
    with pytest.raises(Exception, match="action_rate_hz"):
        GNSSDeniedEnv("fig7-gps", action_rate_hz=7.0)
    env = GNSSDeniedEnv("fig7-gps")
    assert env.observation_space.shape == (len(OBS_NAMES),)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))


@pytest.mark.slow
@pytest.mark.filterwarnings("error::UserWarning")  # the checker's advice is a failure here
def test_passes_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, scenario=short("fig9-multimode"))
    check_env(env.unwrapped, skip_render_check=True)


def test_observation_bounds_are_finite_and_true_of_a_diverged_estimate():
    """Flags in [0, 1], counts, standard deviations and time from their least value, the time
    to the run's end; an estimate beyond float32 is clipped into the space, not inf."""
    env = GNSSDeniedEnv(short("fig7-gps"))
    space = env.observation_space
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    i = {name: j for j, name in enumerate(OBS_NAMES)}
    assert space.low[i["mode_gps"]] == 0.0 and space.high[i["mode_failsafe"]] == 1.0
    assert space.low[i["std_x_m"]] == -1.0 and space.low[i["satellites"]] == 0.0
    assert 40.0 <= space.high[i["time_s"]] < 40.0001
    env.reset(seed=0)
    env.unwrapped._run.st.nav[0]["nav"][0] = 1e300  # as a diverged filter would leave it
    env.unwrapped._run.st.nav[0]["nav"][1] = np.nan
    obs = env.unwrapped._observation()
    assert space.contains(obs) and obs[0] == np.float32(3e38) and obs[1] == 0.0


@pytest.mark.slow
def test_reset_makes_the_loop_ready_for_the_steps():
    """reset() compiles (or loads) the loop for the episode's arguments, so the first step
    is a step like any other; the compile itself may use two cores, as quadnav.simulate's."""
    env = gym.make(ENV_ID, scenario=short("fig9-multimode"))
    env.reset(seed=3)
    run = env.unwrapped._run
    before = dict(run.kernel.overloads)
    assert tuple(numba.typeof(a) for a in (*run.args, 10)) in before
    env.step(env.action_space.sample())
    assert dict(run.kernel.overloads) == before  # nothing more compiled


@pytest.mark.slow
def test_reset_seed_is_deterministic_and_seeds_differ():
    env = gym.make(ENV_ID, scenario=short("fig9-multimode"))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(1000, 4)).astype(np.float32)

    def policy_from(actions):
        it = iter(actions)
        return lambda obs: next(it)

    a = fly(env, policy_from(actions), seed=7)
    b = fly(env, policy_from(actions), seed=7)
    c = fly(env, policy_from(actions), seed=8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert len(a[1]) == 400  # 40 s at 10 Hz
    assert not np.array_equal(a[0], c[0])
    res = env.unwrapped.result()
    assert res.seed == 8 and res.time[-1] == pytest.approx(c[2]["time_s"])


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, fields",
    [
        ("fig9-multimode", {"gps.denial.start_s": 25.0}),  # the paper's switching UKF
        # IMU, buildings, wind, and a barometer whose samples fall across the steps' boundaries
        ("urban-delivery", {"estimator.strategy": "fused-ekf", "barometer.preset": "bmp388"}),
    ],
)
def test_autopilot_reproduces_simulate_bit_for_bit(name, fields):
    """The environment's compiled step is the loop's tick: with the scenario's own controller
    (autopilot) it gives what quadnav.simulate gives, for both compiled families."""
    from quadnav.sim.loop import simulate

    sc = short(name, **fields)
    env = GNSSDeniedEnv(sc, autopilot=True, action_rate_hz=20.0)
    _, _, info = fly(env, lambda obs: env.action_space.sample(), seed=5)
    assert info["end_reason"] == "completed"
    got, want = env.unwrapped.result(), simulate(sc, seed=5)
    for name in ("time", "state", "estimate", "covariance_diag", "reference", "mode"):
        assert np.array_equal(getattr(got, name), getattr(want, name), equal_nan=True), name
    assert got.events == want.events
    # The agent flies the same family too (the same compiled step).
    agent = GNSSDeniedEnv(sc)
    obs, _ = agent.reset(seed=5)
    for _ in range(50):
        obs, _, terminated, truncated, info = agent.step(path_following_policy(agent, obs))
    assert not terminated and info["distance_m"] < 3.0


@pytest.mark.slow
def test_observation_is_the_estimate_not_the_truth():
    """GNSS denied at 20-30 s and a strapdown accelerometer with a turn-on bias: during the
    outage the observed position is the drifting estimate, not the true one."""
    sc = short(
        "fig9-multimode",
        **{
            "gps.denial.start_s": 20.0,
            "gps.denial.duration_s": 10.0,
            "accelerometer.model": "strapdown",
            "accelerometer.bias_mps2": 0.05,
        },
    )
    env = GNSSDeniedEnv(sc)
    obs, _ = env.reset(seed=2)
    gaps, modes = [], []
    while True:
        obs, _, terminated, truncated, info = env.step(path_following_policy(env, obs))
        truth = env.true_state()
        nav = env._run.st.nav[0]["nav"]
        assert np.array_equal(obs[0:3], nav[0:3].astype(np.float32))  # the estimate
        gaps.append(np.linalg.norm(obs[0:3] - truth[0:3]))
        modes.append(info["mode"])
        if terminated or truncated:
            break
    gaps, modes = np.array(gaps), np.array(modes)
    assert "accelerometer" in modes
    assert np.all(gaps > 0.0)
    assert np.max(gaps[modes == "accelerometer"]) > 0.1  # dead reckoning drifts from the truth
    assert obs[OBS_NAMES.index("satellites")] >= 4  # GPS back at the end


@pytest.mark.slow
def test_path_following_baseline_beats_random_on_fig7():
    env = gym.make(ENV_ID, scenario="fig7-gps")  # the whole 220 s flight
    env.action_space.seed(0)
    _, base, base_info = fly(env, lambda obs: path_following_policy(env, obs), seed=1)
    _, rand, _ = fly(env, lambda obs: env.action_space.sample(), seed=1)
    assert base_info["end_reason"] == "completed" and len(base) == 2200
    assert base.sum() > 0.1 * rand.sum()  # returns are negative: a tenth of the error or less
    assert -base.sum() / 220.0 < 0.5  # mean distance from the reference point [m]


@pytest.mark.slow
def test_an_event_that_ends_the_run_terminates_with_the_time_left_charged():
    sc = short("fig7-gps", **{"safety.max_distance_m": 3.0})
    env = GNSSDeniedEnv(sc, distance_cap_m=10.0)
    climb_then_east = lambda obs: np.array([1.0, 0.0, 0.5, 0.0], dtype=np.float32)  # noqa: E731
    _, rewards, info = fly(env, climb_then_east, seed=1)
    assert info["end_reason"] == "diverged"
    left = 40.0 - info["time_s"]
    assert left > 20.0
    assert rewards[-1] < -10.0 * left  # the cap times the time left, and the last step's own
    assert env.result().end_reason == "diverged"


def test_the_docs_observation_table_is_the_spaces_bounds():
    """docs/ecosystem.md said ``Box(-inf, inf)`` while the space is finite (issue 26): its
    observation table now gives each entry's bounds, and this checks them, the entries' count
    and the headline against :func:`quadnav.gym.env.observation_bounds` (no flight)."""
    import re
    from pathlib import Path

    from quadnav.gym.env import N_OBS, OBS_LIMIT, observation_bounds

    doc = (Path(__file__).parents[1] / "docs" / "ecosystem.md").read_text()
    section = doc.split("### Observation: what the flight computer knows")[1].split("###")[0]
    assert f"`Box(low, high, shape=({N_OBS},), float32)`" in section
    assert "Box(-inf" not in section
    duration = 123.0
    low, high = observation_bounds(duration)
    seen = []
    for first, last, lo, hi in re.findall(
        r"^\| (\d+)(?:-(\d+))? \|.*\| \[([^,\]]+), ([^\]]+)\] \|$", section, flags=re.M
    ):
        rows = range(int(first), int(last or first) + 1)
        seen.extend(rows)
        lo_v = float(lo)
        hi_v = duration if hi == "duration" else float(hi)
        for j in rows:
            assert low[j] == pytest.approx(lo_v, rel=0.02), (j, OBS_NAMES[j])
            assert high[j] == pytest.approx(hi_v, rel=0.02), (j, OBS_NAMES[j])
    assert seen == list(range(N_OBS))
    assert float(np.float32(OBS_LIMIT)) == pytest.approx(3e38, rel=0.02)
