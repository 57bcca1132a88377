"""Bench suites the bench tests share (imported by the tests, not collected)."""

__all__ = ["TINY"]

#: A suite of two classical agents on every kind of entry, small enough for a default test.
TINY = """
agents: [dob, two-dof]
headline: [case2, test]
scenarios:
  - {name: case2, scenario: case2, episodes: 1, settle: 5.0}
  - {name: test, scenario: test, episodes: 3, seed: 0, settle: 1.0}
sweeps:
  - {name: K_N, scenario: test, key: plant.K_N, values: [0.5, 1.5], episodes: 2}
families:
  - {name: steps, scenario: family_steps, episodes: 2, settle: 1.0}
family_base: two-dof
"""
