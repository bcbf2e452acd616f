"""Fly quadnav/GNSSDenied-v0 with a random policy and with a path-following baseline, and
print their returns (nothing is trained).

    python examples/gym_random_policy.py [scenario] [seed]

The baseline (quadnav.gym.path_following_policy) commands the path's velocity plus half a
metre per second per metre of position error, from the observation alone; the scenario's
PI-D loops fly it. For reference the scenario's own path-following controller (the
environment's ``autopilot=True``, the action ignored) is flown on the same seed.
"""

from __future__ import annotations

import sys
import time

import gymnasium as gym
import numpy as np

import quadnav.gym  # noqa: F401  (registers quadnav/GNSSDenied-v0)
from quadnav.gym import ENV_ID, path_following_policy


def episode(env: gym.Env, policy, seed: int) -> tuple[float, int, dict]:
    """Return, steps and last info of one episode."""
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return total, steps, info


def main() -> None:
    scenario = sys.argv[1] if len(sys.argv) > 1 else "fig7-gps"
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    env = gym.make(ENV_ID, scenario=scenario)
    env.action_space.seed(seed)
    policies = {
        "random": lambda obs: env.action_space.sample(),
        "path-following baseline": lambda obs: path_following_policy(env, obs),
    }
    for name, policy in policies.items():
        t0 = time.perf_counter()
        ret, steps, info = episode(env, policy, seed)
        wall = time.perf_counter() - t0
        print(
            f"{name:>26}: return {ret:10.1f} m s over {steps} steps "
            f"({info['time_s']:.0f} s flown, {info['end_reason']}, {wall:.1f} s wall)"
        )
    auto = gym.make(ENV_ID, scenario=scenario, autopilot=True)
    ret, steps, info = episode(auto, lambda obs: np.zeros(4, dtype=np.float32), seed)
    print(f"{'scenario PI-D (autopilot)':>26}: return {ret:10.1f} m s ({info['end_reason']})")


if __name__ == "__main__":
    main()
