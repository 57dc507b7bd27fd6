"""The environment factory of the collector: gymnasium ids, gymnasium-robotics ones registered as needed."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec


def ensure_env_registered(env_id: str) -> None:
    """
    Register the gymnasium-robotics environments when ``env_id`` is one of them (PointMaze, AntMaze, ...).

    :param env_id: Gymnasium environment id
    """
    if env_id in gym.registry:
        return
    try:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    except ImportError:  # pragma: no cover
        pass


def spec_differences(first: EnvSpec, other: EnvSpec) -> list[str]:
    """
    How two environment specs of one id differ in the arguments that shape the task (dynamics, rewards, maze, time
    limit; not ``render_mode``).

    :return: One ``"<argument>: <first's> against <other's>"`` per argument that differs (``<default>``: not given,
        the registration's value)
    """
    settings = [
        {"max_episode_steps": spec.max_episode_steps, **{k: v for k, v in spec.kwargs.items() if k != "render_mode"}}
        for spec in (first, other)
    ]

    def shown(values: dict[str, Any], key: str) -> str:
        return repr(values[key]) if key in values else "<default>"

    differ = sorted(key for key in settings[0].keys() | settings[1].keys() if settings[0].get(key) != settings[1].get(key))
    return [f"{key}: {shown(settings[0], key)} against {shown(settings[1], key)}" for key in differ]


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """
    :param env_id: Gymnasium environment id (gymnasium-robotics ids are registered as needed)
    :param env_kwargs: Keyword arguments of ``gym.make``
    :return: The environment
    """
    ensure_env_registered(env_id)
    try:
        return gym.make(env_id, **(env_kwargs or {}))
    except TypeError as error:
        if not env_kwargs:
            raise
        # An argument the environment's constructor does not take (a typo in --env-kwargs), or a value of the wrong
        # type: say which call failed
        raise ValueError(f"{env_id} could not be made with the environment arguments {env_kwargs}: {error}") from error
