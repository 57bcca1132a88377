"""The ranges of the algorithms' hyperparameters, checked when a config is read.

SB3 checks few of its arguments, late and in its own words: ``gamma: 2.0`` trains until
torch fails, ``n_steps: 0`` and ``batch_size: 1`` are ``AssertionError``\\ s, a
``batch_size`` above the rollout trains with a warning, ``net_arch: "128,128"`` is an
error from torch that names no field. :func:`check_hyperparams` checks every value
against :data:`RANGES` (and the batch against the rollout or the replay buffer) before
anything is built or written, naming the key; :func:`check_policy_kwargs` does the same
for ``policy_kwargs``. ``dob train`` then builds the model once more before writing the
run folder, so that whatever SB3 itself refuses is refused before the folder exists too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from dob_env.errors import ConfigError, check_int

__all__ = ["ACTIVATIONS", "POLICY_KEYS", "RANGES", "check_hyperparams", "check_policy_kwargs"]

#: ``key: (kind, low, high, low_open, high_open, may_be_none)``; ``kind`` is ``"int"``,
#: ``"float"`` or ``"bool"``; ``None`` bounds are unbounded.
RANGES: dict[str, tuple] = {
    "learning_rate": ("float", 0.0, None, True, False, False),
    "gamma": ("float", 0.0, 1.0, True, False, False),
    "gae_lambda": ("float", 0.0, 1.0, False, False, False),
    "n_steps": ("int", 1, None, False, False, False),
    "batch_size": ("int", 1, None, False, False, False),
    "n_epochs": ("int", 1, None, False, False, False),
    "clip_range": ("float", 0.0, None, True, False, False),
    "clip_range_vf": ("float", 0.0, None, True, False, True),
    "ent_coef": ("float", 0.0, None, False, False, False),
    "vf_coef": ("float", 0.0, None, False, False, False),
    "max_grad_norm": ("float", 0.0, None, True, False, False),
    "target_kl": ("float", 0.0, None, True, False, True),
    "normalize_advantage": ("bool", None, None, False, False, False),
    "use_sde": ("bool", None, None, False, False, False),
    "use_sde_at_warmup": ("bool", None, None, False, False, False),
    "sde_sample_freq": ("int", -1, None, False, False, False),
    "stats_window_size": ("int", 1, None, False, False, False),
    "rms_prop_eps": ("float", 0.0, None, True, False, False),
    "use_rms_prop": ("bool", None, None, False, False, False),
    "buffer_size": ("int", 1, None, False, False, False),
    "learning_starts": ("int", 0, None, False, False, False),
    "tau": ("float", 0.0, 1.0, True, False, False),
    "gradient_steps": ("int", -1, None, False, False, False),
    "target_update_interval": ("int", 1, None, False, False, False),
    "policy_delay": ("int", 1, None, False, False, False),
    "target_policy_noise": ("float", 0.0, None, False, False, False),
    "target_noise_clip": ("float", 0.0, None, False, False, False),
    "optimize_memory_usage": ("bool", None, None, False, False, False),
}
#: Algorithms whose PPO-style update splits one rollout of ``n_steps * n_envs`` samples
#: into mini-batches of ``batch_size`` (SB3 asserts ``batch_size > 1`` for them).
_MINIBATCH = ("ppo", "recurrent_ppo")
#: Algorithms with a replay buffer (their batch comes from ``buffer_size`` samples).
_OFF_POLICY = ("sac", "td3", "ddpg")
#: Largest number of samples a rollout or replay buffer may hold (about 1 GB of float32
#: observations of a 100-entry observation; a typo guard).
MAX_BUFFER = 10**7

#: policy_kwargs keys accepted (plain data only; activation functions by name).
POLICY_KEYS = {
    "net_arch",
    "log_std_init",
    "activation_fn",
    "ortho_init",
    "squash_output",
    "n_critics",
    "share_features_extractor",
    "use_sde",
    "full_std",
    "lstm_hidden_size",
    "n_lstm_layers",
    "enable_critic_lstm",
    "shared_lstm",
}
#: Activation functions of ``policy_kwargs.activation_fn`` (torch.nn classes by name).
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu", "silu")
_POLICY_RANGES: dict[str, tuple] = {
    "log_std_init": ("float", None, None, False, False, False),
    "ortho_init": ("bool", None, None, False, False, False),
    "squash_output": ("bool", None, None, False, False, False),
    "n_critics": ("int", 1, 16, False, False, False),
    "share_features_extractor": ("bool", None, None, False, False, False),
    "use_sde": ("bool", None, None, False, False, False),
    "full_std": ("bool", None, None, False, False, False),
    "lstm_hidden_size": ("int", 1, 4096, False, False, False),
    "n_lstm_layers": ("int", 1, 16, False, False, False),
    "enable_critic_lstm": ("bool", None, None, False, False, False),
    "shared_lstm": ("bool", None, None, False, False, False),
}
#: Largest layer of ``net_arch`` (a typo guard: 10**6 units are 10**12 weights).
MAX_UNITS = 4096


def _check(name: str, value: Any, spec: tuple) -> None:
    kind, low, high, low_open, high_open, may_be_none = spec
    if value is None and may_be_none:
        return
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(name, f"expected true or false, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        what = "an integer" if kind == "int" else "a number"
        raise ConfigError(name, f"expected {what}, got {value!r}")
    if kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(name, f"expected an integer, got {value!r}")
        value = int(value)
    elif not math.isfinite(value):
        raise ConfigError(name, f"must be finite, got {value!r}")
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        if high is None:
            bound = f"be {'>' if low_open else '>='} {low:g}"
        elif low is None:
            bound = f"be {'<' if high_open else '<='} {high:g}"
        else:
            left, right = "(" if low_open else "[", ")" if high_open else "]"
            bound = f"lie in {left}{low:g}, {high:g}{right}"
        raise ConfigError(name, f"must {bound}, got {value!r}")


def check_hyperparams(
    section: str, algo: str, hyperparams: Mapping, n_envs: int, defaults: Mapping
) -> None:
    """Check the algorithm arguments of a config against :data:`RANGES`.

    Parameters
    ----------
    section : str
        The env section's name (the prefix of the fields named).
    algo : str
        One of :data:`agents.config.ALGOS`.
    hyperparams : mapping
        The algorithm's arguments (the env section without RL Zoo's own keys).
    n_envs : int
        Environments per rollout.
    defaults : mapping
        The algorithm's defaults (its constructor's), for the keys the config leaves out.

    Raises
    ------
    ConfigError
        Naming ``<section>.<key>``: a value out of range or of the wrong type, a
        ``batch_size`` larger than the rollout (``n_steps * n_envs``) or the replay buffer,
        or a buffer of more than :data:`MAX_BUFFER` samples.
    """
    for key, value in hyperparams.items():
        if key in RANGES:
            _check(f"{section}.{key}", value, RANGES[key])

    def value(key: str) -> int:
        return int(hyperparams.get(key, defaults.get(key)))

    if algo in ("ppo", "a2c", "recurrent_ppo"):
        n_steps = value("n_steps")
        rollout = n_steps * n_envs
        if rollout > MAX_BUFFER:
            raise ConfigError(
                f"{section}.n_steps",
                f"n_steps * n_envs = {rollout} samples per rollout, more than {MAX_BUFFER}",
            )
        if algo in _MINIBATCH:
            batch = value("batch_size")
            if batch < 2:
                raise ConfigError(f"{section}.batch_size", f"must be >= 2, got {batch}")
            if batch > rollout:
                raise ConfigError(
                    f"{section}.batch_size",
                    f"{batch} is more than the {rollout} samples of a rollout (n_steps "
                    f"{n_steps} * n_envs {n_envs}); use at most {rollout}",
                )
    if algo in _OFF_POLICY:
        buffer = value("buffer_size")
        if buffer > MAX_BUFFER:
            raise ConfigError(f"{section}.buffer_size", f"{buffer} samples, more than {MAX_BUFFER}")
        batch = value("batch_size")
        if batch > buffer:
            raise ConfigError(
                f"{section}.batch_size",
                f"{batch} is more than the {buffer} samples of the replay buffer (buffer_size)",
            )


def _check_net_arch(name: str, value: Any) -> None:
    def layers(where: str, arch: Any) -> None:
        if isinstance(arch, str) or not isinstance(arch, list | tuple):
            raise ConfigError(
                where, f"expected a list of layer sizes such as [128, 128], got {arch!r}"
            )
        for i, units in enumerate(arch):
            check_int(f"{where}[{i}]", units, 1, MAX_UNITS)

    if isinstance(value, Mapping):
        for key, arch in value.items():
            if key not in ("pi", "vf", "qf"):
                raise ConfigError(f"{name}.{key}", "unknown key; allowed are ['pi', 'qf', 'vf']")
            layers(f"{name}.{key}", arch)
        return
    layers(name, value)


def check_policy_kwargs(name: str, kwargs: Mapping) -> None:
    """Check ``policy_kwargs`` (keys, activation names, layer sizes, types), naming the key.

    Raises
    ------
    ConfigError
        Naming ``<name>.<key>``.
    """
    for key, value in kwargs.items():
        field = f"{name}.{key}"
        if key not in POLICY_KEYS:
            raise ConfigError(field, f"unknown key; allowed are {sorted(POLICY_KEYS)}")
        if key == "activation_fn":
            if value not in ACTIVATIONS:
                raise ConfigError(field, f"expected one of {list(ACTIVATIONS)}, got {value!r}")
        elif key == "net_arch":
            _check_net_arch(field, value)
        else:
            _check(field, value, _POLICY_RANGES[key])
