"""Can the controller identify its sensor's latency online? Two causal estimators, measured.

``two-dof:im+lat`` compares the measurement with the reference delayed by the sensor's
datasheet latency (``sensor.nominal_delay``). Identifying the true delay of each draw
would be worth more (issue 21); this measures two causal estimators that use only what
the controller has (its measurement, its own inputs, the reference) on the first 0.5 s of
the loop as it runs (``two-dof:im+lat``, datasheet latency 2), against the draws' delays:

* **passive**: the quadrature of the DOB's estimate ŵ against ẏ_ref over [0.2, 0.5) s.
  A latency mismatch δ leaves the plant a reference shifted by δ, whose torque the DOB
  supplies in quadrature to the reference; the backlash the inverse does not cancel
  (width 0.3-0.6 against the nominal 0.3) and the disturbance put torque at the same
  line, so the estimate need not order by delay;
* **probing**: a known ±A N m square wave at 50 Hz added as the residual (it is in the
  DOB's known input), and a bank of one prediction per candidate delay 0-3: the lock-in
  phase at 50 Hz of the controller's own compared error (Hann window), matched to the
  phases the nominal model gives with each candidate delay (case2's plant at K_N = K̄N,
  no disturbance, ideal sensor: a design-time calibration, no draw's values).

Printed: the fraction of draws whose delay each picks, on clean sensors (no noise or
quantization) and on the test draws as they are, for two windows (how fast); then what it
is worth, end to end: the settled RMS (window [1, 4) s) of the same draws and sensor
noise with the reference lag set to the datasheet's 2, to each draw's true delay (an
oracle, what a perfect identification gives), and to the probe's pick from 0.5 s on (the
probe off from then). Last, ``two-dof:im`` and ``two-dof:im+lat`` on the test draws of
``dob evaluate --scenario test --episodes 50 --seed 0 --settle 1``, split by drawn delay.

Usage: ``python -m benchmarks.bench_latency_identification [--episodes 50] [--amplitude 2]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from agents.registry import IM_LAT_LOOP, load_agent
from dob_env.envs.residual_task import DEFAULT_RESIDUAL_LIMIT, GainResolver
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.simulation import SIGNALS, ClosedLoop
from train.evaluation.evaluate import episode_metrics, run_episodes

__all__ = ["main"]

_G = {name: i for i, name in enumerate(SIGNALS)}
#: Probing frequency [Hz]: one sample of delay is 18 degrees of phase there.
PROBE_HZ = 50.0
#: Control steps recorded (0.5 s at 100 Hz).
STEPS = 50
#: Candidate delays [samples].
CANDIDATES = (0, 1, 2, 3)


def _run(scenario, amplitude: float, seeds, options=None):
    """The draws and every physics sample of ``two-dof:im+lat`` with the square-wave probe."""
    env = BacklashPendulumResidualVectorEnv(
        num_envs=len(seeds), scenario=scenario, max_episode_steps=None, record_samples=True,
        controller="im_schedule", base="two-dof", **IM_LAT_LOOP,
    )  # fmt: skip
    env.reset(seed=list(seeds), options=options)
    draws = list(env.scenarios)
    recs = []
    for k in range(STEPS):  # ±amplitude held over alternate 10 ms steps: a 50 Hz square wave
        a = (amplitude if k % 2 == 0 else -amplitude) / env.settings.action_scale
        env.step(np.full((len(seeds), 1), a, np.float32))
        recs.append(env.last_samples.copy())
    env.close()
    return draws, np.concatenate(recs, axis=1)


def _lockin(x: np.ndarray, k0: int, k1: int, dt: float) -> np.ndarray:
    k = np.arange(k0, k1)
    return (x[..., k0:k1] * np.hanning(k1 - k0) * np.exp(-2j * np.pi * PROBE_HZ * k * dt)).sum(-1)


def _settled_rms(draws, lags_after, amplitude: float, switch_step: int = STEPS) -> float:
    """Mean settled RMS e of ``two-dof:im+lat``'s loop on ``draws`` (4 s, seeded noise).

    The probe (±``amplitude``) runs for ``switch_step`` control steps, then the lags become
    ``lags_after``; before that they are the datasheet's (2).
    """
    resolver = GainResolver("im_schedule")
    pairs = [resolver.resolve(s) for s in draws]
    loop = ClosedLoop(
        [s for s, _ in pairs],
        [L for _, L in pairs],
        feedforward=[ReferenceFeedforward.nominal(s.plant, shift_known=False) for s, _ in pairs],
        observer_hold=IM_LAT_LOOP["observer_hold"],
        w_hat_lookahead=IM_LAT_LOOP["w_hat_lookahead"],
        reference_lag="nominal",
        max_delay=max(CANDIDATES),
        residual_limit=DEFAULT_RESIDUAL_LIMIT,  # the env's bound on feedforward + probe
    )
    n = len(draws)
    rng = np.random.default_rng(12345)
    state = loop.reset()
    e = []
    for k in range(400):
        if k == switch_step:
            loop.set_reference_lags(range(n), lags_after)
        r = (amplitude if k % 2 == 0 else -amplitude) if k < switch_step else 0.0
        rec = loop.step(state, 10, residual=np.full(n, r), noise=rng.standard_normal((n, 10)),
                        record=True)  # fmt: skip
        e.append(rec[:, :, _G["e_true"]].copy())
    e = np.concatenate(e, axis=1)
    return float(np.sqrt(np.mean(e[:, 1000:] ** 2, axis=1)).mean())


def _split_by_delay(episodes: int) -> None:
    """``two-dof:im`` and ``two-dof:im+lat`` on test (``dob evaluate``'s draws), by drawn delay."""
    print(f"settled RMS e on test ({episodes} draws, seed 0) by the draw's delay:")
    for name in ("two-dof:im", "two-dof:im+lat"):
        batch = run_episodes(load_agent(name), "test", episodes, seed=0)
        rms = np.asarray(episode_metrics(batch, 1.0)["rms_e_settled"]).ravel()
        delay = np.array([s.sensor.delay_steps for s in batch.scenarios])
        parts = ", ".join(
            f"delay {d}: {rms[delay == d].mean():.4f} ({int((delay == d).sum())})"
            for d in sorted(set(delay.tolist()))
        )
        print(f"  {name}: all {rms.mean():.4f}; {parts}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--amplitude", type=float, default=2.0, help="probe [N m]")
    args = parser.parse_args()
    t0 = time.perf_counter()
    seeds = range(args.episodes)
    nominal = {"plant.K_N": 1.0, "disturbance.amplitude": 0.0, "start": "reference"}
    bank = [
        _run("case2", args.amplitude, [0], {**nominal, "sensor.delay_steps": c})[1]
        for c in CANDIDATES
    ]
    dt = 1e-3
    print(f"probe ±{args.amplitude:g} N m at {PROBE_HZ:g} Hz, {args.episodes} draws of test")
    sensors = {
        "clean sensor": {"sensor.noise_std": 0.0, "sensor.quantization": 0.0},
        "test as drawn": None,
    }
    for label, options in sensors.items():
        draws, rec = _run("test", args.amplitude, seeds, options)
        true = np.array([s.sensor.delay_steps for s in draws])
        for k0, k1 in ((50, 250), (50, 500)):
            z = _lockin(rec[:, :, _G["e"]], k0, k1, dt)
            phases = [np.angle(z / _lockin(b[:, :, _G["e"]], k0, k1, dt)[0]) for b in bank]
            pick = np.array(CANDIDATES)[np.argmin(np.abs(np.stack(phases)), axis=0)]
            print(
                f"  {label}, window [{k0}, {k1}) ms: picks the true delay in "
                f"{np.mean(pick == true):.0%} (datasheet 2: {np.mean(true == 2):.0%})"
            )
        if options is None:  # what the last pick is worth on these draws
            picks, test_draws = pick, [dataclasses.replace(s, duration=4.0) for s in draws]
    draws, rec = _run("test", 0.0, seeds)
    true = np.array([s.sensor.delay_steps for s in draws])
    w, yd = rec[:, 200:500, _G["w_hat"]], rec[:, 200:500, _G["ydot_ref"]]
    quad = (w * yd).sum(1) / (yd * yd).sum(1)
    print("passive: quadrature of ŵ per unit ẏ_ref over [0.2, 0.5) s, by true delay")
    for d in sorted(set(true.tolist())):
        q = quad[true == d]
        print(f"  delay {d}: {q.mean():+.3f} ± {q.std():.3f} (n = {q.size})")
    print("settled RMS e [rad] of the same draws and noise, by the lag the controller uses:")
    for label, lags, amp in (
        ("datasheet 2", 2, 0.0),
        ("true delay (oracle)", [s.sensor.delay_steps for s in test_draws], 0.0),
        (f"the probe's pick (probe ±{args.amplitude:g} N m for 0.5 s)", picks, args.amplitude),
        ("the probe, then the datasheet's 2 (its own cost)", 2, args.amplitude),
        (
            "the probe, then the true delay",
            [s.sensor.delay_steps for s in test_draws],
            args.amplitude,
        ),
    ):
        print(f"  {label}: {_settled_rms(test_draws, lags, amp):.5f}")
    _split_by_delay(args.episodes)
    print(f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
