"""Speed-only changes leave every number as it was, on every machine.

Each run is 40 steps of 8 sub-envs with 7-step episodes (so autoreset redraws scenarios about
every step) of the native vector env: its batched autoresets, one work space and the
observation fast paths of issue 15.

- In the same process, on the same BLAS kernel, Gymnasium's ``SyncVectorEnv`` of the single
  envs (one scenario, one loop at a time: the straightforward path) must give the same
  observations, rewards, flags, numeric infos and scenarios, bit for bit.
- What is exact on every machine is pinned by a digest recorded once: the flags, the shapes and
  dtypes, the info keys, the integer and boolean infos and the integer, boolean and string
  leaves of the scenarios held after every step (the integer draws: delays, choices, families).
- The floats are pinned to the values of the tree before the fast paths (the digests this file
  held until issue 20 are reproduced by the current tree on the machine that recorded them)
  with a relative tolerance of 1e-9. The OpenBLAS kernels Prescott, Haswell, SkylakeX and an
  AMD EPYC's own choice move these sums by at most 2e-13 relatively (rounding differences in
  the designs' factorizations, carried through the 7-step episodes), while adding 1e-6 to one
  action of one env at one step moves the sums of the rewards and of |e| by 8e-9 and 1.1e-8.
"""

from __future__ import annotations

import dataclasses
import hashlib

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

from dob_env.envs import RESIDUAL_ID

IM = {"base": "two-dof", "controller": "im_schedule", "observer_hold": "foh"}
N_ENVS, STEPS = 8, 40


def _exact_leaves(obj, path: str = ""):
    """The integer, boolean, string and ``None`` leaves of a scenario, with their paths."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _exact_leaves(getattr(obj, f.name), f"{path}.{f.name}")
    elif isinstance(obj, tuple | list):
        yield (path, "len", len(obj))
        for k, x in enumerate(obj):
            yield from _exact_leaves(x, f"{path}.{k}")
    elif obj is None or isinstance(obj, bool | int | str | np.integer | np.bool_):
        yield (path, type(obj).__name__, obj)


def _scenarios(env) -> tuple:
    if hasattr(env.unwrapped, "scenarios"):
        return tuple(env.unwrapped.scenarios)
    return tuple(e.unwrapped.scenario for e in env.envs)


def _run(mode: str, scenario: str, **kwargs) -> list:
    """Reset (seed 3) and 40 steps of seeded random actions: every output and the scenarios."""
    env = gym.make_vec(
        RESIDUAL_ID,
        num_envs=N_ENVS,
        vectorization_mode=mode,
        scenario=scenario,
        max_episode_steps=7,
        **kwargs,
    )
    out = [(*env.reset(seed=3), _scenarios(env))]
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        out.append((*env.step(rng.uniform(-1, 1, (N_ENVS, 1))), _scenarios(env)))
    env.close()
    return out


def _exact_digest(run: list) -> str:
    """SHA-256 (16 hex digits) of the parts of a run that are exact on every machine."""
    h = hashlib.sha256()
    for record in run:
        obs, info, scenarios = record[0], record[-2], record[-1]
        h.update(repr((obs.shape, str(obs.dtype))).encode())
        for flags in record[2:4] if len(record) == 6 else ():
            h.update(repr((flags.dtype.str, flags.tolist())).encode())
        for key in sorted(info):
            v = np.asarray(info[key])
            h.update(repr((key, v.shape, v.dtype.str)).encode())
            if v.dtype.kind in "iub":
                h.update(v.tobytes())
        h.update(repr([list(_exact_leaves(s)) for s in scenarios]).encode())
    return h.hexdigest()[:16]


def _sums(run: list) -> dict[str, float]:
    """Float summaries of a run: sum of |obs|, of the rewards and of |e| over every step."""
    steps = run[1:]
    return {
        "abs_obs": float(sum(np.abs(r[0].astype(np.float64)).sum() for r in run)),
        "reward": float(sum(r[1].sum() for r in steps)),
        "abs_e": float(sum(np.abs(r[4]["e"]).sum() for r in steps)),
    }


CASES = [
    pytest.param("train", {}, id="train"),
    pytest.param("train_families", {}, id="train_families"),
    pytest.param("test", IM, id="test-im-foh"),
]


@pytest.fixture(scope="module")
def runs() -> dict:
    """The native runs of the three cases, made once for the module's tests."""
    return {c.id: _run("vector_entry_point", c.values[0], **c.values[1]) for c in CASES}


@pytest.mark.parametrize(("scenario", "kwargs"), CASES)
def test_the_fast_vector_env_equals_the_single_envs_bit_for_bit(scenario, kwargs, runs, request):
    native = runs[request.node.callspec.id]
    reference = _run("sync", scenario, **kwargs)
    assert len(native) == len(reference) == STEPS + 1
    for k, (a, b) in enumerate(zip(native, reference, strict=True)):
        assert data_equivalence(a[:-1], b[:-1], exact=True), f"step {k}"
        assert a[-1] == b[-1], f"step {k}: scenarios"


@pytest.mark.parametrize(
    ("case", "want"),
    [
        ("train", "eb373f8542fcf5d1"),
        ("train_families", "f2413e710cf67f29"),
        ("test-im-foh", "8f9f406994f03741"),
    ],
)
def test_the_exact_parts_of_the_runs_are_those_recorded(case, want, runs):
    assert _exact_digest(runs[case]) == want


@pytest.mark.parametrize(
    ("case", "want"),
    [
        (
            "train",
            {
                "abs_obs": 1643.3978151329538,
                "reward": -269.855485308959,
                "abs_e": 5.510222342211625,
            },
        ),
        (
            "train_families",
            {
                "abs_obs": 1513.2411502650357,
                "reward": -268.18539383652774,
                "abs_e": 5.007638057922772,
            },
        ),
        (
            "test-im-foh",
            {
                "abs_obs": 2293.4702499796113,
                "reward": -267.25970484933964,
                "abs_e": 5.095488433804798,
            },
        ),
    ],
)
def test_the_floats_of_the_runs_are_those_recorded_to_1e_9(case, want, runs):
    got = _sums(runs[case])
    assert got == pytest.approx(want, rel=1e-9, abs=0.0)
