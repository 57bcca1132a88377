"""Choose the guard's error level ``e0`` on validation draws and write ``guard.yaml``.

Every candidate ``e0`` (and the unguarded policy) runs validation draws of the training
distributions, ``train`` and ``train_families`` from seed 200000 (neither the bench's
draws, which start at seeds 0 and 100000, nor those the training runs chose their best
model on, 100000 onwards; the bench's families are other files), with every shipped
training seed of the inner agent, the same episodes for every candidate. The score is the mean over the two distributions of the settled RMS error
(from 1 s); the lowest wins. The result, with every candidate's score, is written as the
``guard.yaml`` :mod:`agents.guard` loads.

Usage: ``python -m train.cli.guard_select --inner residual --out
runs/residual_guarded/guard.yaml``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from agents.guard import GuardConfig
from dob_env.files import write_text_atomic
from train.training.guard_level import SEED, VALIDATION, select

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inner", default="residual")
    parser.add_argument("--grid", type=float, nargs="+", default=[0.0015, 0.003, 0.006, 0.012])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--tau", type=float, default=0.5)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    best, scores = select(args.inner, args.grid, args.episodes, args.tau)
    for key, s in scores.items():
        print(f"e0 {key:>7}: " + "  ".join(f"{k} {v:.5f}" for k, v in s.items()))
    if best is None:
        print("the unguarded policy scores best on the validation draws: nothing written")
        return 1
    cfg = GuardConfig(
        inner=args.inner,
        e0=best,
        tau=args.tau,
        description=f"{args.inner} with its correction faded out where the base tracks "
        f"within {best:g} rad (running RMS, {args.tau:g} s)",
        selection={
            "command": "python -m train.cli.guard_select " + " ".join(argv or sys.argv[1:]),
            "validation": f"{', '.join(VALIDATION)}: {args.episodes} episodes from seed {SEED}",
            "scores": scores,
        },
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(
        {k: getattr(cfg, k) for k in ("inner", "e0", "tau", "description", "selection")},
        sort_keys=False,
    )
    write_text_atomic(args.out, text)
    print(f"e0 = {best:g} rad -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
