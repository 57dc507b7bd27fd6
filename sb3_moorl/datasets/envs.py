"""The environment factory of the collector: gymnasium ids, gymnasium-robotics ones registered as needed."""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec, load_env_creator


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


def same_value(a: Any, b: Any) -> bool:
    """Equality of argument values as a spec stores them: a tuple equals the list JSON makes of it, arrays compare."""
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    try:
        return bool(np.all(np.asarray(a == b)))
    except (ValueError, TypeError):  # arrays of other shapes
        return False


def _default_arguments(env_id: str) -> dict[str, Any]:
    """The values an environment takes for arguments not given: its registration's, else its constructor's defaults."""
    registered = gym.registry.get(env_id)
    if registered is None:
        return {}
    defaults: dict[str, Any] = {}
    try:
        entry_point = registered.entry_point
        constructor = load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
        for name, parameter in inspect.signature(constructor).parameters.items():  # type: ignore[arg-type]
            if parameter.default is not inspect.Parameter.empty:
                defaults[name] = parameter.default
    except Exception:  # an entry point that cannot be read: the registration's arguments alone
        defaults = {}
    return {**defaults, **registered.kwargs, "max_episode_steps": registered.max_episode_steps}


def spec_differences(first: EnvSpec, other: EnvSpec) -> list[str]:
    """
    How two environment specs of one id differ in the arguments that shape the task (dynamics, rewards, maze, time
    limit; not ``render_mode``). An argument one of them leaves out takes the environment's default.

    :return: One ``"<argument>: <first's> against <other's>"`` per argument that differs (``(default)``: not given,
        ``<default>``: not given and no default known)
    """
    defaults = _default_arguments(first.id)
    settings = [{**spec.kwargs, "max_episode_steps": spec.max_episode_steps} for spec in (first, other)]
    keys = sorted((settings[0].keys() | settings[1].keys()) - {"render_mode"})

    def value(values: dict[str, Any], key: str) -> Any:
        given = values.get(key)
        return defaults.get(key) if given is None else given

    def shown(values: dict[str, Any], key: str) -> str:
        if values.get(key) is not None:
            return repr(values[key])
        return f"{defaults[key]!r} (default)" if key in defaults else "<default>"

    differ = [key for key in keys if not same_value(value(settings[0], key), value(settings[1], key))]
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
