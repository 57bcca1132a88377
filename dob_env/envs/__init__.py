"""Gymnasium environments of dob-env, registered on ``import dob_env``.

=======================================  ==============================================  ===================
id                                       single env                                      vector env
=======================================  ==============================================  ===================
``dob_env/BacklashPendulumResidual-v1``  residual torque on top of the DOB loop          numpy/numba-batched
``dob_env/ObserverGainTuning-v0``        choose the observer gain L (contextual bandit)  batched
=======================================  ==============================================  ===================

The arguments given to ``gym.make`` and ``gym.make_vec`` are checked before an env is
built (:func:`check_env_kwargs`): an unknown argument, or a string where a number is
expected, is a :class:`~dob_env.errors.ConfigError` naming it. ``num_envs`` is checked
against :data:`MAX_NUM_ENVS` and the memory the sub-envs will take, before the vector env
allocates anything (:func:`check_num_envs`). ``gym.make(..., max_episode_steps=-1)``,
Gymnasium's way to drop the ``TimeLimit``, is refused for these envs: their episodes end
by the time limit only.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import types
import typing

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from dob_env.errors import ConfigError, check_int, is_integer
from dob_env.memory import check_allocation

__all__ = [
    "GAIN_ID",
    "MAX_NUM_ENVS",
    "RESIDUAL_ID",
    "check_env_kwargs",
    "check_num_envs",
    "make_gain_vector_env",
    "make_residual_vector_env",
    "register_envs",
]

RESIDUAL_ID = "dob_env/BacklashPendulumResidual-v1"
GAIN_ID = "dob_env/ObserverGainTuning-v0"

#: Largest ``num_envs`` of one vector env (a documented hard bound, besides the memory).
MAX_NUM_ENVS = 1 << 20
#: The classes (loaded when first used) and, for the arguments they pass on, the function
#: whose parameters those are; and the memory of one sub-env [bytes]: measured with
#: tracemalloc after reset and a few steps (about 8 KiB for the residual env, 40 KiB for
#: the gain env at the defaults), doubled as a margin.
_ENVS = {
    RESIDUAL_ID: {
        "single": "dob_env.envs.residual:BacklashPendulumResidualEnv",
        "vector": "dob_env.envs.residual_vector:BacklashPendulumResidualVectorEnv",
        "arguments": ("dob_env.envs.residual_task", "ResidualSettings", "from_kwargs"),
        "bytes_per_env": 16 << 10,
    },
    GAIN_ID: {
        "single": "dob_env.envs.gain:ObserverGainTuningEnv",
        "vector": "dob_env.envs.gain_vector:ObserverGainTuningVectorEnv",
        "arguments": ("dob_env.envs.gain", "GainTask", "__init__"),
        "bytes_per_env": 80 << 10,
    },
}
_NUMBERS = (int, float)


@functools.cache
def _parameters(env_id: str, kind: str) -> dict[str, object]:
    """``{name: annotation}`` of every keyword the env ``kind`` of ``env_id`` accepts."""
    spec = _ENVS[env_id]
    module, cls, method = spec["arguments"]
    targets = [load_env_creator(spec[kind]).__init__]
    targets.append(getattr(getattr(importlib.import_module(module), cls), method))
    out: dict[str, object] = {}
    for fn in targets:
        try:
            hints = typing.get_type_hints(fn)
        except Exception:  # an annotation that cannot be resolved: no type check for it
            hints = {}
        for name, p in inspect.signature(fn).parameters.items():
            if name in ("self", "cls") or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            out.setdefault(name, hints.get(name, object))
    return out


def _takes_string(annotation) -> bool:
    """Whether a parameter annotated so may be a string (anything but numbers and bools)."""
    if annotation is object:
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return any(_takes_string(a) for a in typing.get_args(annotation))
    if annotation is type(None):
        return False
    return annotation not in (*_NUMBERS, bool)


def check_env_kwargs(env_id: str, kwargs: dict, *, kind: str = "single") -> None:
    """Refuse arguments of a dob-env env that it would not take, before it is built.

    Parameters
    ----------
    env_id : str
        :data:`RESIDUAL_ID` or :data:`GAIN_ID`.
    kwargs : dict
        The keyword arguments ``gym.make`` or ``gym.make_vec`` passes on.
    kind : {"single", "vector"}

    Raises
    ------
    ConfigError
        Naming the first unknown argument (with the allowed ones), or an argument that
        takes a number or a boolean but was given a string (``action_scale='1'``).
    """
    allowed = _parameters(env_id, kind)
    for name, value in kwargs.items():
        if name not in allowed:
            raise ConfigError(name, f"unknown argument of {env_id}; allowed are {sorted(allowed)}")
        if isinstance(value, str) and not _takes_string(allowed[name]):
            raise ConfigError(name, f"expected a number, got the string {value!r}")


def check_num_envs(env_id: str, num_envs) -> int:
    """``num_envs`` as an int, refused beyond :data:`MAX_NUM_ENVS` or the memory there is.

    Raises
    ------
    ConfigError
        Naming ``num_envs``.
    """
    num_envs = check_int("num_envs", num_envs, 1, MAX_NUM_ENVS)
    per = _ENVS[env_id]["bytes_per_env"]
    check_allocation("num_envs", num_envs * per, f"{num_envs} sub-envs of {env_id}")
    return int(num_envs)


def _make_vector(env_id: str, num_envs=1, **kwargs):
    num_envs = check_num_envs(env_id, num_envs)
    check_env_kwargs(env_id, kwargs, kind="vector")
    return load_env_creator(_ENVS[env_id]["vector"])(num_envs=num_envs, **kwargs)


def make_residual_vector_env(num_envs: int = 1, **kwargs):
    """The vector entry point of :data:`RESIDUAL_ID`: checks, then the native vector env."""
    return _make_vector(RESIDUAL_ID, num_envs, **kwargs)


def make_gain_vector_env(num_envs: int = 1, **kwargs):
    """The vector entry point of :data:`GAIN_ID`: checks, then the native vector env."""
    return _make_vector(GAIN_ID, num_envs, **kwargs)


def _checked_make(make):
    """``gym.make`` that checks the arguments of the dob-env envs first (others unchanged)."""
    if getattr(make, "_dob_env_checked", False):
        return make

    @functools.wraps(make)
    def checked(id, max_episode_steps=None, disable_env_checker=None, **kwargs):
        env_id = getattr(id, "id", id)
        if env_id in _ENVS:
            if max_episode_steps is not None and not (
                is_integer(max_episode_steps) and max_episode_steps >= 1
            ):
                why = (
                    f" (Gymnasium's way to drop the TimeLimit, which ends every episode of "
                    f"{env_id})"
                    if max_episode_steps == -1
                    else ""
                )
                raise ConfigError(
                    "max_episode_steps",
                    f"expected an integer >= 1 or None, got {max_episode_steps!r}{why}",
                )
            spec = gym.spec(env_id) if isinstance(id, str) else id
            check_env_kwargs(env_id, {**spec.kwargs, **kwargs})
        return make(
            id,
            max_episode_steps=max_episode_steps,
            disable_env_checker=disable_env_checker,
            **kwargs,
        )

    checked._dob_env_checked = True
    return checked


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent), and check ``gym.make``'s
    arguments for them (:func:`check_env_kwargs`, ``max_episode_steps``)."""
    if RESIDUAL_ID not in gym.registry:
        gym.register(
            id=RESIDUAL_ID,
            entry_point=_ENVS[RESIDUAL_ID]["single"],
            vector_entry_point="dob_env.envs:make_residual_vector_env",
            max_episode_steps=400,  # 4 s at the default 100 Hz control rate
        )
    if GAIN_ID not in gym.registry:
        gym.register(
            id=GAIN_ID,
            entry_point=_ENVS[GAIN_ID]["single"],
            vector_entry_point="dob_env.envs:make_gain_vector_env",
            # No max_episode_steps: the env terminates itself after its one decision; a
            # TimeLimit(1) would add truncated=True to every terminal step (and fail
            # gymnasium's check_env, "Environment truncates after 1 step").
        )
    # gym.make and make_vec's sync/async modes (which call registration.make) go
    # through the check; every other env id is passed on untouched
    gym.make = _checked_make(gym.make)
    gym.envs.registration.make = _checked_make(gym.envs.registration.make)


register_envs()
