"""``dob_env/BacklashPendulumResidual-v1`` against the classical simulator and the API checkers.

The independent references: :func:`dob_env.sim.simulation.simulate` (the same loop run by
``dob simulate``) for zero, constant and arbitrary residual sequences, the documented
reward formula recomputed from the simulator's recording, and the checkers of Gymnasium
and SB3.
"""

import copy
import math
import os
import pickle
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dob_env.designs import load_design
from dob_env.envs import RESIDUAL_ID
from dob_env.envs.observation import OBSERVATION_NAMES, PRIVILEGED_NAMES, RATE_SCALE, SCALES
from dob_env.envs.residual import BacklashPendulumResidualEnv
from dob_env.envs.residual_task import INFO_KEYS
from dob_env.errors import ConfigError, DobEnvError, NonFiniteError
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.randomization import load_distribution
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import simulate

N_SUB = 10
TRAIN_SAMPLE = load_distribution("train").sample(np.random.default_rng(11))


def _make(**kwargs):
    return gym.make(RESIDUAL_ID, **kwargs)


def _rollout(env, actions, seed):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(np.array([a], dtype=np.float32)))
    return out


def test_gymnasium_check_env_passes_with_warnings_as_errors():
    for kwargs in ({}, {"privileged": True, "controller": "none", "scenario": "case2"}):
        env = _make(**kwargs)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)
        env.close()


def test_sb3_check_env_passes_with_warnings_as_errors():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = _make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env, warn=True)
        sb3_check_env(env.unwrapped, warn=True)


def test_make_with_module_prefix_and_default_arguments():
    env = gym.make("dob_env:" + RESIDUAL_ID)
    assert isinstance(env.unwrapped, BacklashPendulumResidualEnv)
    assert env.spec.max_episode_steps == 400
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(OBSERVATION_NAMES),) and obs.dtype == np.float32
    # default: randomized training distribution (sensors on) and the sensor-robust NLP design
    s = env.unwrapped.scenario
    assert s.sensor.noise_std > 0 and s.sensor.quantization > 0
    np.testing.assert_array_equal(env.unwrapped.gain, load_design("nlp_robust"))


@pytest.mark.parametrize(
    ("scenario", "controller", "pattern", "base"),
    [
        ("case2", "nlp_implementable", "zero", "dob"),
        ("case2", "paper", "random", "dob"),
        (TRAIN_SAMPLE, "nlp_implementable", "zero", "dob"),
        (TRAIN_SAMPLE, "nlp_implementable", "random", "dob"),
        (TRAIN_SAMPLE, "none", "zero", "dob"),
        ("case2", "nlp_robust", "zero", "two-dof"),
        (TRAIN_SAMPLE, "nlp_robust", "random", "two-dof"),
    ],
    ids=[
        "case2-zero",
        "case2-paper-random",
        "train-zero",
        "train-random",
        "train-nodob-zero",
        "case2-twodof-zero",
        "train-twodof-random",
    ],
)
def test_episode_equals_simulate_with_the_same_residual_and_noise_seed(
    scenario, controller, pattern, base
):
    """Zero residual = ``dob simulate``; any residual = simulate with it held 10 samples.

    With ``base="two-dof"`` the reference = simulate with the nominal feedforward and the
    bound on the total residual.
    """
    scale, limit, e_scale, c, cd = 0.7, 1.1, 0.1, 0.01, 0.05
    n_steps, seed = 120, 4
    rng = np.random.default_rng(2)
    actions = np.zeros(n_steps) if pattern == "zero" else rng.uniform(-1, 1, n_steps)
    actions = actions.astype(np.float32).astype(np.float64)  # what the env receives
    env = _make(
        scenario=scenario,
        controller=controller,
        residual_limit=limit,
        action_scale=scale,
        base=base,
    )
    steps = _rollout(env, actions, seed)
    s = env.unwrapped.scenario
    L = env.unwrapped.gain
    ff = ReferenceFeedforward.nominal(s.plant) if base == "two-dof" else None
    assert env.unwrapped.feedforward == ff
    kw = {"feedforward": ff, "residual_limit": limit}
    if pattern == "zero":
        sim = simulate(s, L, seed=seed, **kw)
    else:
        residual = np.zeros(s.n_steps)
        residual[: n_steps * N_SUB] = np.repeat(actions * scale, N_SUB)
        sim = simulate(s, L, seed=seed, residual=residual, **kw)
    last = np.arange(1, n_steps + 1) * N_SUB - 1  # the sample each step's observation shows
    infos = [st[4] for st in steps[1:]]
    for key, ref in (("theta", sim.y), ("w_hat", sim.w_hat), ("e", sim.e_true), ("e_meas", sim.e)):
        np.testing.assert_allclose([i[key] for i in infos], ref[last], rtol=0, atol=1e-9)
    for key, ref in (("v", sim.v), ("backlash_output", sim.torque), ("t_dist", sim.t_dist)):
        np.testing.assert_allclose([i[key] for i in infos], ref[last], rtol=0, atol=1e-9)
    np.testing.assert_allclose([i["residual"] for i in infos], sim.residual[last], atol=1e-12)
    at_bound = (np.abs(sim.residual[: n_steps * N_SUB]) >= limit).reshape(n_steps, N_SUB)
    np.testing.assert_allclose([i["at_bound"] for i in infos], at_bound.mean(axis=1))
    # reward: mean true e^2 over the step's samples, costs of the torque and its rate [N m]
    e2 = (sim.e_true[: n_steps * N_SUB] ** 2).reshape(n_steps, N_SUB).mean(axis=1)
    torque = actions * scale
    dr = np.diff(np.concatenate([[0.0], torque]))
    expected = -e2 / e_scale**2 - c * torque**2 - cd * dr**2
    rewards = np.array([st[1] for st in steps[1:]])
    np.testing.assert_allclose(rewards, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        [i["reward_tracking"] for i in infos], -e2 / e_scale**2, rtol=1e-12, atol=1e-12
    )
    assert not any(st[2] or st[3] for st in steps[1:])
    # observation entries from the recording and the reference's closed form
    obs = np.array([st[0] for st in steps[1:]])
    col = {name: j for j, name in enumerate(OBSERVATION_NAMES)}
    np.testing.assert_allclose(
        obs[:, col["tracking_error"]], np.clip(sim.e[last] / 0.1, -10, 10), rtol=1e-6
    )
    np.testing.assert_allclose(obs[:, col["reference"]], sim.y_ref[last], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(obs[:, col["angle"]], sim.y_meas[last], rtol=1e-6, atol=1e-7)
    t_obs = sim.t[last]
    for name, order in (("reference_rate", 1), ("reference_accel", 2)):
        want = s.reference.derivative(t_obs, order) / SCALES[name]
        np.testing.assert_allclose(obs[:, col[name]], want, rtol=1e-6, atol=2e-6)
    np.testing.assert_array_equal(obs[:, col["last_action"]], actions.astype(np.float32))
    np.testing.assert_allclose(
        obs[:, col["residual"]], sim.residual[last] / SCALES["residual"], rtol=1e-6, atol=1e-7
    )


def test_same_seed_gives_identical_rollouts_and_another_seed_differs():
    actions = np.random.default_rng(0).uniform(-1, 1, 60)
    a = _rollout(_make(), actions, seed=7)
    b = _rollout(_make(), actions, seed=7)
    c = _rollout(_make(), actions, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_scenarios_are_drawn_from_np_random_per_reset():
    env = _make(scenario="train")
    env.reset(seed=3)
    first = env.unwrapped.scenario
    env.reset()
    second = env.unwrapped.scenario
    env.reset(seed=3)
    assert env.unwrapped.scenario == first
    assert second != first
    dist = load_distribution("train")
    assert env.unwrapped.scenario == dist.sample(np.random.default_rng(3))


def test_reset_options_override_scenario_keys_for_one_episode():
    env = _make(scenario="case2")
    env.reset(seed=0, options={"plant.K_N": 1.3, "disturbance": {"freq_hz": 2.0}})
    s = env.unwrapped.scenario
    assert s.plant.K_N == 1.3 and s.disturbance.freq_hz == 2.0
    assert s.disturbance.amplitude == load_scenario("case2").disturbance.amplitude
    env.reset(options={"scenario": "case1"})
    assert not env.unwrapped.scenario.backlash.enabled
    env.reset()
    assert env.unwrapped.scenario.plant.K_N == 0.75  # back to the env's scenario
    env.reset(options={"sensor.delay_steps": 3})  # more delay than allocated: re-allocates
    assert env.unwrapped.scenario.sensor.delay_steps == 3


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"plant.mass": 1.0}, "plant.mass"),
        ({"nonsense": 1}, "nonsense"),
        ({"plant": {"K_N": -1.0}}, "plant.K_N"),
        ({"disturbance.freq_hz": "fast"}, "disturbance.freq_hz"),
        ({"dt": 0.002}, "dt"),
        ({"scenario": "no-such-scenario"}, "scenario"),
    ],
)
def test_bad_reset_options_raise_config_error_naming_the_key(options, field):
    env = _make(scenario="case2")
    with pytest.raises(ConfigError) as err:
        env.reset(options=options)
    assert err.value.field == field


@pytest.mark.parametrize(
    ("action", "error"),
    [
        (np.array([np.nan], np.float32), NonFiniteError),
        (np.array([np.inf]), NonFiniteError),
        (np.array([0.1, 0.2], np.float32), ConfigError),
        (np.array([[0.1]], np.float32), ConfigError),
        (np.array(0.1, np.float32), ConfigError),
        (np.array([1], np.int64), ConfigError),
        (np.array([True]), ConfigError),
        (0.5, ConfigError),
        ("a", ConfigError),
    ],
    ids=["nan", "inf", "shape2", "shape1x1", "shape0d", "int", "bool", "float", "str"],
)
def test_bad_actions_raise_a_value_error_naming_the_action(action, error):
    env = _make(scenario="case2")
    env.reset(seed=0)
    with pytest.raises(error, match="action") as err:
        env.step(action)
    assert isinstance(err.value, ValueError) and isinstance(err.value, DobEnvError)


def test_out_of_range_actions_are_clipped_and_counted():
    clipped = _make(scenario="case2")
    plain = _make(scenario="case2")
    clipped.reset(seed=0)
    plain.reset(seed=0)
    for k, a in enumerate([3.0, -2.0, 0.5, 1.0]):
        o1, r1, *_, i1 = clipped.step(np.array([a], np.float32))
        o2, r2, *_, i2 = plain.step(np.array([min(max(a, -1.0), 1.0)], np.float32))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
        assert i1["clipped"] is (abs(a) > 1.0)
        assert i1["clipped_total"] == min(k + 1, 2)
        assert i2["clipped_total"] == 0
    assert clipped.unwrapped.reset(seed=0)[1]["clipped_total"] == 0


def test_rate_observation_is_an_estimate_never_the_true_rate():
    # observer estimate (default with a DOB): equals the simulator's ydot_hat, not omega
    env = _make(scenario=TRAIN_SAMPLE, privileged=True)
    steps = _rollout(env, np.zeros(50), seed=1)
    sim = simulate(env.unwrapped.scenario, env.unwrapped.gain, seed=1)
    last = np.arange(1, 51) * N_SUB - 1
    obs = np.array([st[0] for st in steps[1:]])
    rate = OBSERVATION_NAMES.index("angle_rate_estimate")
    true_rate = len(OBSERVATION_NAMES) + PRIVILEGED_NAMES.index("true_rate")
    np.testing.assert_allclose(obs[:, rate] * RATE_SCALE, sim.ydot_hat[last], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(
        obs[:, true_rate] * RATE_SCALE, sim.omega[last], rtol=1e-6, atol=1e-5
    )
    assert np.max(np.abs(sim.ydot_hat[last] - sim.omega[last])) > 1e-3
    # filtered difference of the measurements (default without a DOB)
    env = _make(scenario=TRAIN_SAMPLE, controller="none", rate_filter_hz=15.0)
    steps = _rollout(env, np.zeros(50), seed=1)
    sim = simulate(env.unwrapped.scenario, None, seed=1)
    # the filter starts at the initial rate (on the reference: y_ref'(0)) and measurement
    y0 = sim.y_ref[0] - steps[0][4]["e_meas"]  # the noise-free measurement at reset
    y = np.concatenate([[y0], sim.y_meas[last]])
    alpha = math.exp(-2 * math.pi * 15.0 * 0.01)
    f, est = env.unwrapped.scenario.initial_state()[1], []
    for k in range(50):
        f = alpha * f + (1 - alpha) * (y[k + 1] - y[k]) / 0.01
        est.append(f)
    obs = np.array([st[0] for st in steps[1:]])
    np.testing.assert_allclose(obs[:, rate] * RATE_SCALE, est, rtol=1e-5, atol=1e-5)


def test_privileged_entries_appear_only_when_asked():
    plain, priv = _make(), _make(privileged=True)
    assert plain.observation_space.shape == (len(OBSERVATION_NAMES),)
    assert priv.observation_space.shape == (len(OBSERVATION_NAMES) + len(PRIVILEGED_NAMES),)
    assert priv.unwrapped.observation_names[-len(PRIVILEGED_NAMES) :] == PRIVILEGED_NAMES
    o1, _ = plain.reset(seed=5)
    o2, _ = priv.reset(seed=5)
    np.testing.assert_array_equal(o1, o2[: len(OBSERVATION_NAMES)])
    s = priv.unwrapped.scenario
    assert o2[len(OBSERVATION_NAMES) + PRIVILEGED_NAMES.index("delta_K")] == pytest.approx(
        (s.plant.K_N - s.plant.K_N_nominal) / s.plant.r_K, rel=1e-6
    )


@pytest.mark.parametrize(
    "kwargs",
    [{"residual_limit": 500.0}, {"theta_limit": 0.05}],
    ids=["huge-residual", "tiny-limit"],
)
def test_divergence_terminates_with_a_finite_observation(kwargs):
    env = _make(scenario="case2", **kwargs)
    env.reset(seed=0)
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
        assert np.all(np.isfinite(obs)) and obs in env.observation_space
        assert math.isfinite(reward)
        if terminated:
            break
    assert terminated is True and truncated is False and info["diverged"] is True
    assert info["reward_divergence"] == -1000.0
    assert reward == pytest.approx(
        info["reward_tracking"]
        + info["reward_action"]
        + info["reward_action_rate"]
        + info["reward_divergence"]
    )


def test_truncation_comes_only_from_the_time_limit():
    env = _make(scenario="case1")
    env.reset(seed=0)
    a = np.zeros(1, np.float32)
    flags = [env.step(a)[2:4] for _ in range(400)]
    assert flags[-1] == (False, True)
    assert all(f == (False, False) for f in flags[:-1])
    raw = env.unwrapped
    raw.reset(seed=0)
    assert not any(raw.step(a)[3] for _ in range(450))


def test_step_returns_python_types_and_documented_info_keys():
    env = _make()
    _, info = env.reset(seed=0)
    assert tuple(info) == INFO_KEYS
    _, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert tuple(info) == INFO_KEYS
    for key, value in info.items():
        expected = {
            "diverged": bool,
            "clipped": bool,
            "clipped_total": int,
            "at_bound_total": int,
        }.get(key, float)
        assert type(value) is expected, key


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_pickle_and_deepcopy_round_trip_continue_identically(how):
    env = _make()
    env.reset(seed=9)
    rng = np.random.default_rng(0)
    for _ in range(37):  # mid noise block, mid episode
        env.step(rng.uniform(-1, 1, 1).astype(np.float32))
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    for _ in range(80):
        a = rng.uniform(-1, 1, 1).astype(np.float32)
        x, y = env.step(a), twin.step(a)
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    np.testing.assert_array_equal(env.reset()[0], twin.reset()[0])  # generator state too


def test_render_rgb_array_and_human():
    env = _make(scenario="case2", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    frame = env.render()
    assert frame.shape == (500, 500, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # something is drawn
    env.close()
    env.close()
    human = _make(scenario="case2", render_mode="human")
    human.reset(seed=0)
    human.step(np.array([0.5], np.float32))
    assert human.render() is None
    human.close()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"controller": "no-such-design"}, "controller"),
        ({"controller": [1.0, 2.0]}, "controller"),
        ({"scenario": 3}, "scenario"),
        ({"control_dt": 0.0125}, "control_dt"),
        ({"residual_limit": -1.0}, "residual_limit"),
        ({"rate_estimate": "true"}, "rate_estimate"),
        ({"privileged": "yes"}, "privileged"),
        ({"residual_in_observer": "no"}, "residual_in_observer"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"max_delay_steps": 0}, "max_delay_steps"),
    ],
)
def test_bad_env_arguments_raise_config_error_naming_the_argument(kwargs, field):
    with pytest.raises(ConfigError) as err:
        BacklashPendulumResidualEnv(**kwargs)
    assert err.value.field == field


@pytest.mark.parametrize("vector", [False, True])
def test_log_tracking_reward_is_log1p_of_the_quadratic_terms_mean_square(vector):
    # the same rollout: the quadratic term is -mean(e^2)/e_scale^2, the log one
    # -log(1 + mean(e^2)/e_floor^2); the dynamics and the other terms are unchanged
    kw = {"scenario": "train", "e_floor": 2e-3}
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (30, 1)).astype(np.float32)
    out = {}
    for reward in ("quadratic", "log"):
        if vector:
            env = gym.make_vec(RESIDUAL_ID, num_envs=3, vectorization_mode="vector_entry_point",
                               tracking_reward=reward, **kw)  # fmt: skip
        else:
            env = gym.make(RESIDUAL_ID, tracking_reward=reward, **kw)
        env.reset(seed=7)
        rows = []
        for a in actions:
            _, r, _, _, info = env.step(np.tile(a, (3, 1)) if vector else a)
            rows.append((np.asarray(info["reward_tracking"]), np.asarray(r)))
        out[reward] = rows
    for (q, rq), (g, rg) in zip(out["quadratic"], out["log"], strict=True):
        e2 = -q * 0.1**2
        np.testing.assert_allclose(g, -np.log1p(e2 / 2e-3**2), rtol=1e-12)
        np.testing.assert_allclose(rg - g, rq - q, rtol=1e-9, atol=1e-12)


def test_each_residual_env_default_is_written_once_in_from_kwargs():
    import dataclasses

    from dob_env.envs.residual_task import RESIDUAL_DEFAULTS, ResidualSettings
    from train.bench.config import BenchConfig

    fields = dataclasses.fields(ResidualSettings)
    # the settings carry no default of their own: from_kwargs' signature is the one source
    assert [f.name for f in fields if f.default is not dataclasses.MISSING] == []
    assert set(RESIDUAL_DEFAULTS) == {f.name for f in fields} - {"source", "n_substeps"}
    settings = ResidualSettings.from_kwargs("case2")
    for name, default in RESIDUAL_DEFAULTS.items():
        if default is not None:  # None: resolved from the scenario or another argument
            assert getattr(settings, name) == default, name
    assert settings.action_scale == settings.residual_limit
    bench = BenchConfig(agents=("dob",), headline=())
    assert bench.residual_limit == RESIDUAL_DEFAULTS["residual_limit"]
