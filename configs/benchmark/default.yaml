# The benchmark suite of `dob bench` (train/bench/run.py). Every agent runs the same draws.
description: classical vs learned controllers of the backlash pendulum, El-Shaer & Bajodah
agents: [dob:none, dob:l0, dob:paper, dob:nlp_implementable, dob, two-dof, two-dof:im, two-dof:im+lat, two-dof:im+lat:asrun, cmaes, cmaes:constrained, gain, residual, residual_lstm, residual_lipschitz]
residual_limit: 5.0        # N m, the env default: the 2-DOF feedforward stays below it
headline: [case2, test]
scenarios:
  # The paper's cases start at rest: their slow start-up tail lasts ~4 s (report.md's
  # "Settled windows" measures it), so the settled window is [5, 10) s.
  - {name: case1, scenario: case1, episodes: 1, seed: 0, settle: 5.0}
  - {name: case2, scenario: case2, episodes: 1, seed: 0, settle: 5.0}
  # The distributions start on the reference: settled window [1, 4) s.
  - {name: train, scenario: train, episodes: 50, seed: 100000, settle: 1.0}
  - {name: test, scenario: test, episodes: 50, seed: 0, settle: 1.0}
sweeps:
  - {name: K_N, scenario: test, key: plant.K_N, values: [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75], episodes: 10, seed: 0, settle: 1.0}
  - {name: backlash_width, scenario: test, key: backlash_width, values: [0.0, 0.15, 0.3, 0.45, 0.6], episodes: 10, seed: 0, settle: 1.0}
  - {name: disturbance_freq, scenario: test, key: disturbance.freq_hz, values: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0], episodes: 10, seed: 0, settle: 1.0}
# Held-out signal families (configs/scenarios/family_*.yaml; `sine` is test.yaml). All but
# `rest` start on the reference, so the settled window is [1, 4) s as for test. Ratios are
# to two-dof.
families:
  - {name: sine, scenario: test, episodes: 30, seed: 0, settle: 1.0}
  - {name: steps, scenario: family_steps, episodes: 30, seed: 0, settle: 1.0}
  - {name: multisine, scenario: family_multisine, episodes: 30, seed: 0, settle: 1.0}
  - {name: chirp, scenario: family_chirp, episodes: 30, seed: 0, settle: 1.0}
  - {name: noise, scenario: family_noise, episodes: 30, seed: 0, settle: 1.0}
  - {name: drift, scenario: family_drift, episodes: 30, seed: 0, settle: 1.0}
  - {name: ood, scenario: family_ood, episodes: 30, seed: 0, settle: 1.0}
  # issue 22's three, built from the schema alone: none in any training mixture or eval
  # section. `rest` starts at rest (10 s, case2's settled window [5, 10) s).
  - {name: twoline, scenario: family_twoline, episodes: 30, seed: 0, settle: 1.0}
  - {name: holdramp, scenario: family_holdramp, episodes: 30, seed: 0, settle: 1.0}
  - {name: rest, scenario: family_rest, episodes: 30, seed: 0, settle: 5.0}
family_base: two-dof
seed: 0                    # the report's bootstrap over the families (train/bench/aggregates.py)
quick: {episodes: 10, sweep_episodes: 3, sweep_points: 3}
