"""``import quadnav.gym`` registers the Gymnasium environment ``quadnav/GNSSDenied-v0``.

::

    import gymnasium as gym
    import quadnav.gym  # noqa: F401

    env = gym.make("quadnav/GNSSDenied-v0", scenario="fig9-multimode")
    obs, info = env.reset(seed=1)

The environment is :class:`quadnav.gym.env.GNSSDeniedEnv` (spaces, reward and
termination in its docstring and ``docs/ecosystem.md``). Needs ``pip install 'quadnav[gym]'``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as err:  # pragma: no cover - depends on the environment
    raise ImportError("quadnav.gym needs Gymnasium: pip install 'quadnav[gym]'") from err

from .env import GNSSDeniedEnv, path_following_policy

ENV_ID = "quadnav/GNSSDenied-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="quadnav.gym.env:GNSSDeniedEnv",
        kwargs={"scenario": "fig9-multimode"},
    )

__all__ = ["ENV_ID", "GNSSDeniedEnv", "path_following_policy"]
