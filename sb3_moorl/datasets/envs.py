"""The environment factory of the collector: gymnasium ids, gymnasium-robotics ones registered as needed."""

from __future__ import annotations

from typing import Any

import gymnasium as gym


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
