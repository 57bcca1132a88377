"""``dob_env/ObserverGainTuning-v0``: API checkers, the pole parametrization against
pole placement and the reference design, seeding, vector = single, pickling, divergence,
rewards against the recorded error and the exact-norm metrics, bad input, rendering."""

import copy
import dataclasses
import math
import pickle
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import dob_env  # noqa: F401  (registers the envs)
from dob_env.designs import CONFIG_DIR, L0_POLES, load_design
from dob_env.envs import GAIN_ID
from dob_env.envs.gain import METRIC_KEYS, ObserverGainTuningEnv
from dob_env.envs.gain_param import ObserverGainMap, PoleMap
from dob_env.envs.gain_vector import ObserverGainTuningVectorEnv
from dob_env.envs.sb3 import make_sb3_vec_env
from dob_env.errors import ConfigError, DobEnvError, NonFiniteError
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import simulate
from dob_env.synthesis.problem import evaluate_gain, load_problem

SIGMA, RADIUS = 8.0, 2.0 * math.pi * 40.0
L_REF = load_design("nlp_implementable")


@pytest.fixture(scope="module")
def gain_map():
    return ObserverGainMap(load_scenario("case2").augmented_system(), PoleMap(5, SIGMA, RADIUS))


def _case2_env(**kwargs):
    return ObserverGainTuningEnv("case2", **kwargs)


# --------------------------------------------------------------------------- checkers
def test_gymnasium_check_env_passes_with_warnings_as_errors():
    env = gym.make(GAIN_ID)  # a spec, so that check_env also renders both modes
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_sb3_check_env_passes_with_warnings_as_errors():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = ObserverGainTuningEnv("train", privileged=True, metrics=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env, warn=True)


def test_sb3_ppo_learns_a_few_steps_on_a_dummy_vec_env_of_single_envs():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan

    venv = VecCheckNan(DummyVecEnv([lambda: gym.make(GAIN_ID, metrics=False)] * 2))
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=16)
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    _, rewards, dones, infos = venv.step(action)
    assert dones.all() and np.all(np.isfinite(rewards))
    assert all("rms_e" in info and "terminal_observation" in info for info in infos)


def test_make_vec_uses_the_vector_entry_point_and_declares_its_autoreset_mode():
    envs = gym.make_vec(GAIN_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, ObserverGainTuningVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 12) and obs.dtype == np.float32
    assert envs.observation_space.contains(obs)
    nxt = gym.make_vec(
        GAIN_ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="NextStep"
    )
    assert nxt.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


# --------------------------------------------------------------------------- parametrization
def test_every_action_gives_poles_in_the_region_that_pole_placement_confirms(gain_map):
    aug, pm = gain_map.aug, gain_map.poles
    rng = np.random.default_rng(0)
    random = rng.uniform(-1, 1, (200, 5))
    corners = np.vstack([np.eye(5), -np.eye(5), -np.ones((1, 5)), np.ones((1, 5))])
    for a in np.vstack([random, corners]):
        p = pm.poles(a)
        assert p.real.max() <= -SIGMA * (1 - 1e-12)
        assert np.abs(p).max() <= RADIUS * (1 + 1e-12)
        # The characteristic polynomial of A~ - L C~ (well conditioned even for the repeated
        # poles of the corners) is the one the poles define.
        L = gain_map.gain(a)
        want = np.real(np.poly(p))
        np.testing.assert_allclose(np.poly(aug.error_matrix(L)), want, rtol=1e-8, atol=1e-12)
    for a in random:  # distinct poles: the eigenvalues themselves
        eig = np.sort_complex(aug.eigenvalues(gain_map.gain(a)))
        np.testing.assert_allclose(eig, np.sort_complex(pm.poles(a)), rtol=0, atol=1e-6 * RADIUS)
    # An independent algorithm (python-control's pole placement) gives the same gain.
    for a in rng.uniform(-0.9, 0.9, (20, 5)):
        np.testing.assert_allclose(gain_map.gain(a), aug.place(pm.poles(a)), rtol=1e-6)


def test_parametrization_covers_the_reference_design_and_l0(gain_map):
    a_ref = gain_map.action(L_REF)
    assert np.all(np.abs(a_ref) <= 1.0)
    np.testing.assert_allclose(gain_map.gain(a_ref), L_REF, rtol=1e-9)
    L0 = gain_map.aug.place(L0_POLES)  # all-real poles, one of them on Re = -sigma
    a0 = gain_map.action(L0)
    assert np.all(np.abs(a0) <= 1.0)
    np.testing.assert_allclose(gain_map.gain(a0), L0, rtol=1e-9)


def test_inverse_map_reproduces_the_poles_of_any_action(gain_map):
    pm = gain_map.poles
    for a in np.random.default_rng(1).uniform(-1, 1, (300, 5)):
        back = pm.poles(pm.action(pm.poles(a)))
        np.testing.assert_allclose(
            np.sort_complex(back), np.sort_complex(pm.poles(a)), rtol=1e-9, atol=1e-9
        )


def test_inverse_map_rejects_poles_outside_the_region():
    pm = PoleMap(5, SIGMA, RADIUS)
    with pytest.raises(ConfigError, match="outside the region"):
        pm.action([-4.0, -20.0, -30.0, -40.0, -50.0])  # slower than sigma
    with pytest.raises(ConfigError, match="outside the region"):
        pm.action([-300.0, -20.0, -30.0, -40.0, -50.0])  # faster than R
    with pytest.raises(ConfigError, match="conjugate"):
        pm.action([-20.0, -30 + 5j, -30 - 6j, -40.0, -50.0])


def test_gain_is_continuous_through_the_double_pole(gain_map):
    pm = gain_map.poles
    a = np.array([0.0, 0.3, 0.0, -0.2, 0.5])
    _, omega, _ = pm.factors(a)
    x = math.log(omega[0] / SIGMA)
    lo, hi = -math.acos(math.exp(-x)), min(x, math.log(RADIUS / SIGMA) - x)
    a[2] = 2.0 * (-lo / (hi - lo)) - 1.0  # psi_1 = 0: a double real pole
    steps = [1e-4, 1e-5, 1e-6]
    jumps = []
    for h in steps:
        lo_a, hi_a = a.copy(), a.copy()
        lo_a[2] -= h
        hi_a[2] += h
        jumps.append(np.max(np.abs(gain_map.gain(hi_a) - gain_map.gain(lo_a)) / np.abs(L_REF)))
    # Lipschitz: the jump shrinks in proportion to the step.
    assert jumps[1] < 0.2 * jumps[0] and jumps[2] < 0.2 * jumps[1]


# --------------------------------------------------------------------------- episodes
def test_reference_design_beats_the_slowest_poles_on_case2(gain_map):
    env = _case2_env()
    env.reset(seed=0)
    _, r_ref, term, trunc, info = env.step(gain_map.action(L_REF))
    assert term and not trunc
    np.testing.assert_allclose(info["L"], L_REF, rtol=1e-9)
    _, r_slow, *_ = env.step(-np.ones(5))  # all five poles at -sigma
    assert r_ref > r_slow
    assert r_ref > -0.1 > r_slow


def test_reward_is_minus_the_rms_of_the_recorded_true_error():
    env = _case2_env(render_mode="rgb_array")
    env.reset(seed=0)
    a = np.array([0.2, -0.3, 0.4, 0.5, -0.6])
    _, reward, _, _, info = env.step(a)
    _, record = env._last
    e = record[2]
    assert reward == pytest.approx(-math.sqrt(np.mean(e**2)), rel=1e-12)
    # and the simulator run on its own agrees
    sim = simulate(env.episode.scenario, info["L"])
    assert reward == pytest.approx(-sim.rms_e, rel=1e-12)


def test_info_holds_the_exact_table1_metrics_of_the_chosen_gain(gain_map):
    env = _case2_env()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(5))
    expected = evaluate_gain(
        load_problem(CONFIG_DIR / "synthesis" / "paper_implementable.yaml"), info["L"]
    )
    for key in METRIC_KEYS:
        assert info[key] == expected.as_dict()[key], key
    assert info["stable"] and info["max_re_eig"] <= -SIGMA
    no_metrics = _case2_env(metrics=False)
    no_metrics.reset(seed=0)
    _, r2, _, _, info2 = no_metrics.step(np.zeros(5))
    assert "wu_t" not in info2 and info2["stable"]
    assert info2["max_re_eig"] == pytest.approx(info["max_re_eig"], rel=1e-9)
    assert r2 == info["reward_tracking"]


def test_metrics_of_a_repeated_gain_equal_a_fresh_computation_for_every_gain(gain_map):
    env = _case2_env()
    for action in (np.zeros(5), np.full(5, 0.3), np.zeros(5)):  # the last one is memoized
        env.reset(seed=0)
        _, _, _, _, info = env.step(action)
        expected = evaluate_gain(
            load_problem(CONFIG_DIR / "synthesis" / "paper_implementable.yaml"), info["L"]
        )
        for key in METRIC_KEYS:
            assert info[key] == expected.as_dict()[key], key


def test_sampled_penalty_charges_the_sampled_24b_the_synthesis_reports(gain_map):
    env = _case2_env(penalty_wu_t_sampled=3.0)
    plain = _case2_env()
    for action in (np.zeros(5), np.full(5, 0.5)):
        env.reset(seed=0)
        plain.reset(seed=0)
        _, reward, _, _, info = env.step(action)
        _, reward0, _, _, _ = plain.step(action)
        expected = evaluate_gain(
            load_problem(CONFIG_DIR / "synthesis" / "paper_implementable.yaml"), info["L"]
        ).wu_t_sampled
        assert info["wu_t_sampled"] == pytest.approx(expected, rel=1e-9)
        assert reward == pytest.approx(reward0 - 3.0 * max(expected - 1.0, 0.0), rel=1e-12)
    with pytest.raises(ConfigError, match="metrics"):
        _case2_env(metrics=False, penalty_wu_t_sampled=1.0)


def test_penalties_add_the_weighted_constraint_violations():
    env = _case2_env(penalty_wu_t=2.0, penalty_wp_s=3.0, penalty_decay=5.0)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(5))
    assert info["wu_t"] > 1.0  # a = 0 violates (24b)
    gamma = 2.0
    expected = (
        -info["rms_e"]
        - 2.0 * max(info["wu_t"] - 1.0, 0.0)
        - 3.0 * max(info["wp_s"] - gamma, 0.0)
        - 5.0 * max(info["max_re_eig"] + SIGMA, 0.0)
    )
    assert reward == pytest.approx(expected, rel=1e-12)
    assert info["penalty"] > 0
    relaxed = _case2_env(penalty_decay=1.0, sigma=4.0)  # poles may now sit right of -sigma_S
    relaxed.reset(seed=0)
    _, r_slow, _, _, info_slow = relaxed.step([-1.0, 0.3, 0.2, 0.6, -0.4])  # real pole at -4
    assert info_slow["max_re_eig"] == pytest.approx(-4.0, rel=1e-9)
    expected = -info_slow["rms_e"] - 4.0
    assert r_slow == pytest.approx(expected, rel=1e-9)
    with pytest.raises(ConfigError, match="metrics"):
        _case2_env(metrics=False, penalty_wu_t=1.0)


def test_divergence_terminates_with_a_finite_observation_and_penalized_reward():
    env = _case2_env(metrics=False, divergence_penalty=7.0)
    obs0, _ = env.reset(seed=0)
    # Five poles at -R on a 1 kHz loop: the sampled loop with backlash diverges.
    obs, reward, term, trunc, info = env.step(np.ones(5))
    assert info["diverged"] and term and not trunc
    assert 0.0 < info["diverged_at"] < 4.0
    assert reward == -7.0
    assert np.all(np.isfinite(obs)) and np.array_equal(obs, obs0)
    assert info["rms_e"] == math.inf
    assert simulate(env.episode.scenario, info["L"]).diverged  # the simulator agrees


def test_same_seed_gives_an_identical_episode_and_another_seed_does_not():
    def run(seed):
        env = gym.make(GAIN_ID)
        obs, _ = env.reset(seed=seed)
        out = env.step(np.linspace(-0.5, 0.5, 5).astype(np.float32))
        return obs, out

    (o1, s1), (o2, s2), (o3, _) = run(7), run(7), run(8)
    assert np.array_equal(o1, o2) and not np.array_equal(o1, o3)
    assert s1[1] == s2[1]
    for key in s1[4]:
        np.testing.assert_array_equal(s1[4][key], s2[4][key])


def test_vector_env_equals_single_envs_with_the_same_seeds_same_step():
    N, seed = 3, 11
    venv = ObserverGainTuningVectorEnv(N)
    obs, _ = venv.reset(seed=seed)
    acts = np.random.default_rng(2).uniform(-1.2, 1.2, (N, 5)).astype(np.float32)
    obs2, rew, term, trunc, info = venv.step(acts)
    assert term.all() and not trunc.any()
    for i in range(N):
        env = ObserverGainTuningEnv()
        o, _ = env.reset(seed=seed + i)
        assert np.array_equal(o, obs[i])
        o_end, r, _, _, inf = env.step(acts[i])
        assert r == rew[i]
        assert np.array_equal(info["final_obs"][i], o_end)
        for key, value in inf.items():
            np.testing.assert_array_equal(info["final_info"][key][i], value, err_msg=key)
        o_next, _ = env.reset()  # same step autoreset = the next reset of the single env
        assert np.array_equal(o_next, obs2[i])


def test_vector_env_equals_single_envs_on_the_parallel_kernel_next_step():
    N, seed = 70, 3  # >= kernel.PARALLEL_MIN_ENVS
    venv = ObserverGainTuningVectorEnv(N, autoreset_mode="NextStep", metrics=False)
    obs, _ = venv.reset(seed=seed)
    acts = np.random.default_rng(4).uniform(-1, 1, (N, 5))
    _, rew, term, _, info = venv.step(acts)
    assert term.all()
    _, rew_reset, term_reset, _, _ = venv.step(acts)  # next-step autoreset: reward 0
    assert not term_reset.any() and np.all(rew_reset == 0.0)
    for i in range(0, N, 7):
        env = ObserverGainTuningEnv(metrics=False)
        o, _ = env.reset(seed=seed + i)
        assert np.array_equal(o, obs[i])
        _, r, _, _, inf = env.step(acts[i])
        assert r == rew[i]
        np.testing.assert_array_equal(info["L"][i], inf["L"])


def test_vector_env_disabled_autoreset_needs_a_masked_reset():
    venv = ObserverGainTuningVectorEnv(2, autoreset_mode="Disabled", metrics=False)
    venv.reset(seed=[5, 9])
    venv.step(np.zeros((2, 5)))
    with pytest.raises(ConfigError, match="reset_mask"):
        venv.step(np.zeros((2, 5)))
    obs, _ = venv.reset(options={"reset_mask": np.array([True, True])})
    single = ObserverGainTuningEnv(metrics=False)
    single.reset(seed=9)
    single.step(np.zeros(5))
    assert np.array_equal(obs[1], single.reset()[0])


def test_pickle_and_deepcopy_round_trip_reproduce_the_episode():
    env = ObserverGainTuningEnv("train", render_mode="rgb_array")
    env.reset(seed=3)
    env.render()
    a = np.full(5, 0.25)
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        _, r1, _, _, i1 = clone.step(a)
        _, r0, _, _, i0 = copy.deepcopy(env).step(a)
        assert r1 == r0 and np.array_equal(i1["L"], i0["L"])
        assert clone.render().shape == env.render().shape
    venv = ObserverGainTuningVectorEnv(2, metrics=False)
    venv.reset(seed=0)
    clone = pickle.loads(pickle.dumps(venv))
    assert np.array_equal(clone.step(np.zeros((2, 5)))[1], venv.step(np.zeros((2, 5)))[1])


# --------------------------------------------------------------------------- options
def test_reset_options_override_the_scenario_and_name_bad_keys():
    env = ObserverGainTuningEnv("train", metrics=False)
    env.reset(seed=0, options={"scenario": "case1", "set": {"plant.K_N": 1.4}})
    assert env.episode.scenario.plant.K_N == 1.4 and not env.episode.scenario.backlash.enabled
    _, _, _, _, info = env.step(np.zeros(5))
    assert info["K_N"] == 1.4
    env.reset(seed=0, options={"set": ["reference.freq_hz=0.5"]})
    assert env.episode.obs[8] == pytest.approx(0.5)
    env.reset(seed=0, options={"scenario": "case2", "set": {"plant": {"K_N": 1.3}}})
    assert env.episode.scenario.plant == dataclasses.replace(load_scenario("case2").plant, K_N=1.3)
    with pytest.raises(ConfigError, match=r"options\.foo"):
        env.reset(options={"foo": 1})
    with pytest.raises(ConfigError, match=r"options\.set\.plant\.mass"):
        env.reset(options={"set": {"plant.mass": 1.0}})
    with pytest.raises(DobEnvError, match=r"options\.set\.plant\.m"):
        env.reset(options={"set": {"plant.m": -1.0}})
    with pytest.raises(ConfigError, match=r"scenario\.plant\.m"):
        env.reset(options={"set": {"plant.m": 500.0}})  # outside the observation bound
    with pytest.raises(ConfigError, match=r"options\.scenario"):
        env.reset(options={"scenario": "no_such_scenario"})


def test_constructor_rejects_bad_arguments_naming_them():
    with pytest.raises(ConfigError, match="internal_model"):
        ObserverGainTuningEnv(internal_model="oracle")
    with pytest.raises(ConfigError, match="radius"):
        ObserverGainTuningEnv(problem="paper")  # that problem sets no pole bound
    with pytest.raises(ConfigError, match="radius"):
        ObserverGainTuningEnv(radius=4.0)  # below sigma
    with pytest.raises(ConfigError, match="render_mode"):
        ObserverGainTuningEnv(render_mode="ascii")
    with pytest.raises(ConfigError, match="num_envs"):
        ObserverGainTuningVectorEnv(0)
    with pytest.raises(ConfigError, match="autoreset_mode"):
        ObserverGainTuningVectorEnv(2, autoreset_mode="sometimes")


def test_tuned_internal_model_follows_the_vibration_frequency():
    env = ObserverGainTuningEnv("train", internal_model="tuned", metrics=False)
    obs, _ = env.reset(seed=1)
    s = env.episode.scenario
    assert obs[6] == pytest.approx(s.disturbance.freq_hz, rel=1e-6)
    assert s.exo.modes[0].omega == pytest.approx(s.disturbance.omega)
    noisy = ObserverGainTuningEnv("train", internal_model="tuned", freq_error=0.1, metrics=False)
    o1, _ = noisy.reset(seed=1)
    o2, _ = noisy.reset(seed=1)
    assert o1[6] == o2[6] and o1[6] != pytest.approx(obs[6], rel=1e-4)
    _, reward, _, _, info = noisy.step(np.zeros(5))
    assert np.isfinite(reward) and np.all(np.isfinite(info["L"]))


def test_privileged_observation_appends_the_hidden_scenario_facts():
    env = ObserverGainTuningEnv("case2", privileged=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (19,) and env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[12:], [0.75, 1.0, 0.15, -0.15, 1.0, 5.0, 0.0], rtol=1e-6)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("action", "error", "match"),
    [
        ([0.0, np.nan, 0.0, 0.0, 0.0], NonFiniteError, "finite"),
        ([0.0, np.inf, 0.0, 0.0, 0.0], NonFiniteError, "finite"),
        (np.zeros(4), ConfigError, "shape"),
        (np.zeros((1, 5)), ConfigError, "shape"),
        (np.zeros(5, dtype=complex), ConfigError, "dtype"),
        (np.zeros(5, dtype=bool), ConfigError, "dtype"),
        (["a"] * 5, ConfigError, "dtype"),
    ],
)
def test_bad_actions_raise_a_value_error_naming_the_action(action, error, match):
    env = _case2_env(metrics=False)
    env.reset(seed=0)
    with pytest.raises(error, match=match) as exc:
        env.step(action)
    assert isinstance(exc.value, ValueError) and exc.value.field == "action"


def test_out_of_range_actions_are_clipped_and_counted():
    env = _case2_env(metrics=False)
    env.reset(seed=0)
    _, r_big, _, _, info = env.step([2.0, -3.0, 0.1, 0.2, 0.3])
    assert info["action_clipped"] == 2
    _, r_clip, _, _, info_clip = env.step([1.0, -1.0, 0.1, 0.2, 0.3])
    assert info_clip["action_clipped"] == 0 and r_big == r_clip
    venv = ObserverGainTuningVectorEnv(2, metrics=False)
    venv.reset(seed=0)
    _, _, _, _, vinfo = venv.step(np.array([[5.0, 0, 0, 0, 0], [0.0] * 5]))
    assert vinfo["final_info"]["action_clipped"].tolist() == [1, 0]
    with pytest.raises(ConfigError, match="shape"):
        venv.step(np.zeros(5))


def test_step_before_reset_is_refused():
    with pytest.raises(gym.error.ResetNeeded):
        _case2_env().step(np.zeros(5))
    with pytest.raises(ConfigError, match="reset"):
        ObserverGainTuningVectorEnv(2).step(np.zeros((2, 5)))


# --------------------------------------------------------------------------- rendering
def test_rgb_array_frames_before_and_after_an_episode_and_human_mode():
    env = _case2_env(render_mode="rgb_array", metrics=False)
    env.reset(seed=0)
    before = env.render()
    env.step(np.zeros(5))
    after = env.render()
    assert before.dtype == np.uint8 and before.ndim == 3 and before.shape[2] == 3
    assert after.shape == before.shape and not np.array_equal(after, before)
    human = _case2_env(render_mode="human", metrics=False)
    human.reset(seed=0)
    human.step(np.zeros(5))
    assert human.render() is None
    human.close()
    human.close()
    venv = ObserverGainTuningVectorEnv(2, render_mode="rgb_array", metrics=False)
    venv.reset(seed=0)
    venv.step(np.zeros((2, 5)))
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == before.shape


def test_rendering_without_matplotlib_raises_dependency_not_installed(monkeypatch):
    env = _case2_env(render_mode="rgb_array", metrics=False)
    env.reset(seed=0)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(gym.error.DependencyNotInstalled, match="matplotlib"):
        env.render()


@pytest.mark.parametrize("mode", ["SameStep", "NextStep"])
def test_sb3_adapter_of_the_vector_env_equals_a_dummy_vec_env_of_single_envs(mode):
    from stable_baselines3.common.vec_env import DummyVecEnv

    N, seed = 3, 21
    adapter = make_sb3_vec_env(GAIN_ID, N, seed=seed, metrics=False, autoreset_mode=mode)
    dummy = DummyVecEnv([lambda: gym.make(GAIN_ID, metrics=False)] * N)
    dummy.seed(seed)
    assert np.array_equal(adapter.reset(), dummy.reset())
    for k in range(2):
        acts = np.random.default_rng(k).uniform(-1, 1, (N, 5)).astype(np.float32)
        o_a, r_a, d_a, i_a = adapter.step(acts)
        o_d, r_d, d_d, i_d = dummy.step(acts)
        assert np.array_equal(o_a, o_d) and np.array_equal(r_a, r_d) and d_a.all() and d_d.all()
        for ia, id_ in zip(i_a, i_d, strict=True):
            assert np.array_equal(ia["terminal_observation"], id_["terminal_observation"])
            assert ia["rms_e"] == id_["rms_e"]
            assert ia["TimeLimit.truncated"] is False


def test_sb3_ppo_learns_a_few_steps_through_the_sb3_adapter():
    from stable_baselines3 import PPO

    venv = make_sb3_vec_env(GAIN_ID, 4, seed=0, metrics=False)
    model = PPO("MlpPolicy", venv, n_steps=4, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=16)
    assert model.num_timesteps == 16
