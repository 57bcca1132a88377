"""What each step from ``two-dof`` to ``two-dof:im+lat`` buys: settled RMS on case2 and test.

Every variant is the zero-residual 2-DOF agent with some of the classical improvements of
issue 12, evaluated by the one evaluator on the same draws: case2 (one episode, window
[5, 10) s) and the test distribution (50 draws, window [1, 4) s, 95 % bootstrap CI), with
the robust metrics of its gains ((24b) on the continuous model and on the sampled loop,
the fraction of episodes whose gain breaks one of them) and the diverged fraction.

Variants: the observer gain (``nlp_robust``, ``nlp_robust_sampled``, the schedule
``im_schedule`` with a mode at the reference frequency), the observer's discretization
(``zoh``, the paper's, or its exact first-order-hold form ``foh``), ŵ read half a sample
ahead (``la``), and whether the backlash inverse's shift is part of the DOB's known input
(``inv-in-obs``, today's ``two-dof``) or of the actuator; and the comparison with the
reference delayed by the sensor's datasheet latency (``two-dof:im+lat``, issue 21).

Usage: ``python -m benchmarks.bench_classical_variants [--episodes 50]``.
"""

from __future__ import annotations

import argparse
import time

from agents.classical import TwoDofAgent
from train.evaluation.evaluate import evaluate

__all__ = ["VARIANTS", "main"]

#: (label, controller, loop kwargs)
VARIANTS = (
    ("two-dof (nlp_robust, zoh, inv-in-obs)", "nlp_robust", {}),
    ("+ foh observer", "nlp_robust", {"observer_hold": "foh"}),
    (
        "+ foh, inverse in the actuator",
        "nlp_robust",
        {"observer_hold": "foh", "inverse_in_observer": False},
    ),
    (
        "+ foh, inverse in the actuator, ŵ half a sample ahead",
        "nlp_robust",
        {"observer_hold": "foh", "inverse_in_observer": False, "w_hat_lookahead": 5e-4},
    ),
    (
        "nlp_robust_sampled, foh, inverse in the actuator, la",
        "nlp_robust_sampled",
        {"observer_hold": "foh", "inverse_in_observer": False, "w_hat_lookahead": 5e-4},
    ),
    ("im_schedule, zoh, inv-in-obs", "im_schedule", {}),
    (
        "im_schedule, foh, inv-in-obs, la",
        "im_schedule",
        {"observer_hold": "foh", "w_hat_lookahead": 5e-4},
    ),
    (
        "two-dof:im (im_schedule, foh, inverse in the actuator, la)",
        "im_schedule",
        {"observer_hold": "foh", "inverse_in_observer": False, "w_hat_lookahead": 5e-4},
    ),
    (
        "two-dof:im+lat (+ the reference delayed by the datasheet latency)",
        "im_schedule",
        {
            "observer_hold": "foh",
            "inverse_in_observer": False,
            "w_hat_lookahead": 5e-4,
            "reference_lag": "nominal",
        },
    ),
)


def _row(label: str, controller: str, loop: dict, episodes: int) -> str:
    agent = TwoDofAgent(controller, label, loop=loop)
    c2 = evaluate(agent, "case2", episodes=1, settle=5.0)
    te = evaluate(agent, "test", episodes=episodes, settle=1.0)
    m, rob = te["metrics"], te["robust"]
    ci = m["rms_e_settled"]["ci95"]
    worst = rob.get("worst", {})
    return (
        f"| {label} | {c2['metrics']['rms_e_settled']['mean']:.2e} | "
        f"{m['rms_e_settled']['mean']:.4f} [{ci[0]:.4f}, {ci[1]:.4f}] | {m['diverged_fraction']:.0%} | "
        f"{worst.get('wu_t', float('nan')):.4f} | {worst.get('wu_t_sampled', float('nan')):.4f} | "
        f"{rob.get('violation_fraction', 0.0):.0%} |"
    )


def main(argv=None) -> None:
    """Print the Markdown table (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    print(
        "| variant | case2 settled RMS | test settled RMS [95 % CI] | diverged (test) | "
        "‖WuT‖∞ worst | ‖WuT‖∞ sampled worst | gains breaking (24) |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, controller, loop in VARIANTS:
        print(_row(label, controller, loop, args.episodes), flush=True)
    print(f"\n{len(VARIANTS)} variants in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
