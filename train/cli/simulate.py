"""``dob simulate``: run one closed-loop scenario and report rms_e, max_abs_e, rms_u, rms_v.

Examples
--------
``dob simulate --scenario configs/scenarios/case2.yaml --controller paper --json``
``dob simulate --scenario case1 --controller none --set duration=5.0 --plot e.png``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from dob_env.designs import CONTROLLER_NAMES, is_schedule, resolve_controller
from dob_env.errors import ConfigError
from dob_env.plain import finite_or_none
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import SimulationResult, check_recording, extract_w2, simulate
from train.cli.argtypes import seed_int
from train.io.figures import check_plot_path, save_figure

__all__ = ["add_arguments", "report", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``dob simulate``."""
    parser.add_argument(
        "--scenario",
        required=True,
        help="scenario YAML file, or a name in configs/scenarios/ (case1, case2)",
    )
    parser.add_argument(
        "--controller",
        default="paper",
        metavar="|".join(CONTROLLER_NAMES) + "|PATH",
        help="observer gain: none (no DOB), l0 (pole placement), paper (§5.1), nlp "
        "(configs/designs/nlp.yaml) or a design file (default: paper)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set plant.K_N=1.4 (repeatable)",
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the sensor noise")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument(
        "--plot",
        type=Path,
        metavar="PNG",
        help="write e(t) and ŵ2 vs T_dist to this file (.png, .pdf or .svg)",
    )


def report(result: SimulationResult, controller: str, L) -> dict:
    """The fields ``dob simulate`` prints (non-finite values as ``None``)."""
    s = result.scenarios[0]
    return {
        "controller": controller,
        "L": None if L is None else [float(x) for x in L],
        "rms_e": finite_or_none(result.rms_e),
        "max_abs_e": finite_or_none(result.max_abs_e),
        "rms_u": finite_or_none(result.rms_u),
        "rms_v": finite_or_none(result.rms_v),
        "rms_e_meas": finite_or_none(result.rms_e_meas),
        "diverged": result.diverged,
        "diverged_at": finite_or_none(result.diverged_at),
        "duration": s.duration,
        "dt": s.dt,
        "backlash": s.backlash.enabled,
        "K_N": s.plant.K_N,
    }


def run(args: argparse.Namespace) -> int:
    """Run ``dob simulate``; bad input raises a :class:`~dob_env.errors.DobEnvError`."""
    if args.plot is not None:
        check_plot_path(args.plot, field="--plot")
    scenario = load_scenario(args.scenario, args.overrides)
    # --plot records 2 runs at once (extract_w2): check the larger recording now
    check_recording(scenario, 1 if args.plot is None else 2)
    if is_schedule(args.controller):
        raise ConfigError(
            "--controller",
            f"{args.controller} is a gain schedule over the reference frequency; dob simulate "
            "runs one observer gain (a name or a design file). The schedule runs in the agent "
            f"two-dof:im: dob evaluate --agent two-dof:im --scenario {args.scenario}",
        )
    L = resolve_controller(args.controller, scenario.augmented_system())
    result = simulate(scenario, L, seed=args.seed)
    out = report(result, args.controller, L)
    out["scenario"] = str(args.scenario)
    if args.plot is not None:
        _plot(args.plot, scenario, L, result, args.seed)
        out["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        _table(out)
    return 0


def _table(out: dict) -> None:
    table = Table(title=escape(f"dob simulate: {out['scenario']} (controller {out['controller']})"))
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key in ("rms_e", "max_abs_e", "rms_u", "rms_v", "rms_e_meas"):
        value = out[key]
        table.add_row(key, "inf (diverged)" if value is None else f"{value:.6g}")
    table.add_row("diverged", str(out["diverged"]))
    if out["diverged"]:
        table.add_row(escape("diverged_at [s]"), f"{out['diverged_at']:.4g}")
    table.add_row(escape("duration / dt [s]"), f"{out['duration']:g} / {out['dt']:g}")
    gain = "none" if out["L"] is None else np.array2string(np.array(out["L"]), precision=6)
    table.add_row("L (tf2ss)", escape(gain))
    if "plot" in out:
        table.add_row("plot", escape(out["plot"]))
    Console().print(table)


def _plot(path: Path, scenario, L, result: SimulationResult, seed: int) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise ConfigError("--plot", "matplotlib is not installed") from exc
    w2 = extract_w2(scenario, L, seed=seed)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(result.t, result.e_true, lw=0.8)
    ax1.set_ylabel("e = y_ref − y [rad]")
    ax1.set_title(f"tracking error, RMS {result.rms_e:.4g}")
    ax2.plot(w2.t, w2.t_dist, "-.", lw=0.8, label="T_dist")
    ax2.plot(w2.t, w2.w_hat2, lw=0.8, label="ŵ2 = ŵ − ŵ1")
    if result.diverged:
        for ax in (ax1, ax2):
            ax.axvline(result.diverged_at, color="red", ls=":", label="diverged (frozen after)")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("[N m]")
    ax2.legend(loc="upper right")
    fig.tight_layout()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        plt.close(fig)
        raise ConfigError("--plot", f"cannot write {path}: {exc.strerror}") from exc
    try:
        save_figure(fig, path, dpi=120, field="--plot")
    except OSError as exc:
        raise ConfigError("--plot", f"cannot write {path}: {exc.strerror}") from exc
