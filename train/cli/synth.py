"""``dob synth``: solve the observer-gain synthesis (24)/(38) of a problem config.

``--method all`` runs every synthesis method and prints Table 1 with a column per method,
beside the paper's three columns when the config is the paper's problem.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from dob_env.analysis.loop import DesignMetrics
from dob_env.designs import is_schedule, load_design, save_design
from dob_env.errors import ConfigError
from dob_env.files import check_new_file, check_writable
from dob_env.synthesis.compare import (
    compare_methods,
    format_table1,
    paper_columns,
    runnable_methods,
    table1_rows,
)
from dob_env.synthesis.problem import (
    check_necessary_conditions,
    evaluate_gain,
    load_problem,
    loop_model,
)
from dob_env.synthesis.registry import available_methods, synthesize
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning
from dob_env.synthesis.schedule import (
    ReferenceSchedule,
    load_schedule,
    save_schedule,
    synthesize_schedule,
)
from train.io.figures import check_plot_path, save_figure

__all__ = [
    "add_arguments",
    "all_json",
    "parse_method_options",
    "plot_methods",
    "plot_result",
    "result_json",
    "run",
]


_ROWS = (
    ("||Wu T||_inf        (24b) < 1", "wu_t"),
    ("||Wu T_d||_inf      (24b), sampled loop", "wu_t_sampled"),
    ("||Wu T_d||_inf      (24b), loop as it runs", "wu_t_sampled_as_run"),
    ("spectral radius, (K_N, delay) corners", "rho_sampled"),
    ("||Wp (1-Q)||_inf    (24c) <= gamma", "wp_s"),
    ("max Re lambda       (24d) <= -sigma_S", "max_re_eig"),
    ("max |lambda| [rad/s]", "max_abs_eig"),
    ("band objective      (38)", "band_objective"),
    ("band peak [Hz]", "band_peak_hz"),
    ("Q cut-off [Hz]", "cutoff_hz"),
    ("Q(0)", "q_dc"),
    ("feasible", "feasible"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob synth``."""
    parser.add_argument(
        "--config", required=True, type=Path, help="synthesis problem YAML (configs/synthesis/)"
    )
    parser.add_argument(
        "--method",
        default="nlp",
        help=f"synthesis method (available: {', '.join(available_methods())}), or 'all' "
        "for Table 1 with a column per method",
    )
    parser.add_argument(
        "--option",
        dest="method_options",
        action="append",
        default=[],
        metavar="METHOD.KEY=VALUE",
        help="option of one method, e.g. --option global.runs=2 or --option nonsmooth.starts=4 "
        "(repeatable; nlp takes its options from the config: --set solver.KEY=VALUE)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument(
        "--save",
        type=Path,
        help="write the design file to this new path (an existing file only with --force)",
    )
    parser.add_argument(
        "--force", action="store_true", help="let --save overwrite an existing file"
    )
    parser.add_argument(
        "--plot",
        type=Path,
        help="write the objective history (Fig. 5) to PATH and a Bode plot (Fig. 6) to "
        "PATH with '_bode' before the suffix",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set solver.starts=1 (repeatable)",
    )
    parser.add_argument(
        "--schedule",
        metavar="START:STOP:STEP",
        help="synthesize a gain schedule over the reference frequency [Hz] instead of one "
        "design: the config's LAST internal-model mode moves along the grid; --save writes "
        "the schedule file (configs/designs/)",
    )
    parser.add_argument(
        "--fallback",
        default=None,
        help="with --schedule: the design for references without a line in the band "
        "(e.g. nlp_robust_sampled)",
    )
    parser.add_argument(
        "--warm-start",
        default=None,
        metavar="DESIGN",
        help="start the nlp method from this design alone (a name in configs/designs/ or a "
        "path): the repair of a design for a tightened problem. With --schedule, a "
        "schedule: a point whose gain already satisfies the problem keeps it unchanged, "
        "the others are re-synthesized from it",
    )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )


def _finite_or_none(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def result_json(res: SynthesisResult) -> dict:
    """The JSON object ``dob synth --json`` prints (non-finite numbers become ``null``)."""
    out = res.as_dict()
    out["metrics"] = {k: _finite_or_none(v) for k, v in out["metrics"].items()}
    return out


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.6g}"  # nan: not computed for this problem
    return str(v)


def _table(res: SynthesisResult, l0: DesignMetrics) -> str:
    lines = [
        f"dob synth: method {res.method}, {res.seconds:.2f} s, {res.iterations} iterations "
        f"({res.get('total_iterations', res.iterations)} over all starts)",
        f"  {res.message}",
        "",
        f"  {'quantity':40s} {'L0':>14s} {'design':>14s}",
    ]
    m = res.metrics.as_dict()
    l0d = l0.as_dict()
    for label, key in _ROWS:
        lines.append(f"  {label:40s} {_fmt(l0d[key]):>14s} {_fmt(m[key]):>14s}")
    if math.isnan(m["rho_sampled"]) and math.isnan(l0d["rho_sampled"]):
        lines.append("  (spectral radius: -, the config sets no sampled.stability corners)")
    lines.append("")
    lines.append("  L (tf2ss) = [" + ", ".join(f"{v:.8g}" for v in res.L) + "]")
    return "\n".join(lines)


def plot_result(res: SynthesisResult, path: Path) -> list[Path]:
    """Write Fig. 5 (objective history) to ``path`` and Fig. 6 (Bode) beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dob_env.analysis.freqresp import system_response

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    hist = res.history
    it = np.arange(len(hist["objective"]))
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.semilogy(it, hist["objective"], "-", label="band objective (38)")
    ax.semilogy(it, hist["wu_t"], "--", label=r"$\|W_u T\|_\infty$ (24b)")
    exact = [i for i, p in enumerate(hist["phase"]) if p == "exact"]
    if exact:
        ax.semilogy(exact, np.asarray(hist["objective"])[exact], "o", label="exact-norm check")
    ax.axhline(1.0, color="gray", lw=0.8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("value")
    ax.set_title(f"Evolution of the objective ({res.method}, cf. Fig. 5)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120, field="--plot")

    loop = loop_model(res.problem)
    w = np.geomspace(1e-2, 1e4, 2000)
    hz = w / (2 * np.pi)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.loglog(hz, 1.0 / np.abs(system_response(loop.Wp, w)), "-.", label=r"$1/W_p$")
    for label, L, style in (("initial L0", res.L0, "--"), ("optimized L", res.L, "-")):
        ax.loglog(hz, np.abs(system_response(loop.one_minus_Q(L), w)), style, label=f"1-Q, {label}")
    lo, hi = res.problem.band_hz
    ax.axvspan(lo, hi, color="gray", alpha=0.1, label="objective band")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("magnitude")
    ax.set_title("Bode magnitude of 1/Wp and 1-Q (cf. Fig. 6)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    bode = path.with_name(f"{path.stem}_bode{path.suffix or '.png'}")
    save_figure(fig, bode, dpi=120, field="--plot")
    return [path, bode]


def parse_method_options(items, methods) -> dict[str, dict]:
    """``["global.runs=2", ...]`` -> ``{"global": {"runs": 2}}`` (values parsed as YAML).

    Raises
    ------
    ConfigError
        For a malformed item, a method not in ``methods``, or an ``nlp`` option (``nlp``
        reads its options from the config's ``solver`` section).
    """
    import yaml

    out: dict[str, dict] = {}
    for item in items:
        key, sep, text = item.partition("=")
        method, dot, name = key.partition(".")
        if not sep or not dot or not method or not name:
            raise ConfigError("--option", f"expected METHOD.KEY=VALUE, got {item!r}")
        if method not in methods:
            raise ConfigError(
                "--option", f"method {method!r} is not run here (runs: {list(methods)})"
            )
        if method == "nlp":
            raise ConfigError(
                "--option", "nlp takes its options from the config: --set solver.KEY=VALUE"
            )
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError("--option", f"cannot parse the value of {key}: {text!r}") from exc
        out.setdefault(method, {})[name] = value
    return out


def all_json(results, skipped: dict[str, str], rows, paper) -> dict:
    """The JSON object ``dob synth --method all --json`` prints."""
    clean_rows = [
        {
            **r,
            "ours": {k: _finite_or_none(v) for k, v in r["ours"].items()},
        }
        for r in rows
    ]
    return {
        "method": "all",
        "methods": [r.method for r in results],
        "results": {r.method: result_json(r) for r in results},
        "skipped": dict(skipped),
        "table1": clean_rows,
        "paper": paper,
    }


def plot_methods(results, path: Path) -> list[Path]:
    """Objective history of every method on one figure (cf. Fig. 5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for res in results:
        obj = np.asarray(res.history.get("objective", []), dtype=float)
        if obj.size:
            ax.semilogy(np.arange(obj.size), obj, "-", label=res.method)
    ax.set_xlabel("iteration (each method's own)")
    ax.set_ylabel("band objective (38)")
    ax.set_title("Evolution of the objective per method (cf. Fig. 5)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120, field="--plot")
    return [path]


def _run_all(args, problem, progress: bool) -> int:
    """``--method all``: every method, Table 1; exit 0 if at least one design is feasible."""
    check_necessary_conditions(problem)
    names, skipped = runnable_methods()
    options = parse_method_options(args.method_options, names)
    notes: dict[str, str] = {}
    results = compare_methods(problem, names, progress, options=options, notes=notes)
    skipped = {**skipped, **notes}
    paper = paper_columns(problem)
    rows = table1_rows(results, paper)
    feasible = [r for r in results if r.feasible]
    best = min(feasible, key=lambda r: r.objective) if feasible else None
    if best is not None and args.save is not None:
        _save(
            args,
            problem,
            best,
            f"dob synth --config {args.config} --method all (best: {best.method})",
        )
    written = []
    if args.plot is not None:
        try:
            written = plot_methods(results, args.plot)
        except OSError as exc:
            raise ConfigError("--plot", f"cannot write {args.plot}: {exc.strerror}") from exc
    if args.json:
        print(json.dumps(all_json(results, skipped, rows, paper)))
    else:
        title = f"Table 1, every method: {args.config}"
        if paper is not None and problem.max_pole_magnitude is not None:
            title += (
                f" (|lambda| <= {problem.max_pole_magnitude:.4g} rad/s here; the paper's "
                "columns solve the problem without that bound)"
            )
        print(format_table1(rows, title=title))
        print()
        for r in results:
            print(f"  {r.method}: {r.message}")
        for name, why in skipped.items():
            print(f"  {name}: skipped, {why}")
        if paper is not None:
            print("  paper columns: printed values (configs/paper_values.yaml), comparison only")
        if best is not None:
            print(
                f"  best: {best.method}, L (tf2ss) = ["
                + ", ".join(f"{v:.8g}" for v in best.L)
                + "]"
            )
        for p in ([args.save] if args.save and best is not None else []) + written:
            print(f"  wrote {p}")
    if best is None:
        sys.stderr.write(
            "dob synth: warning: no method found a design feasible by the exact norms\n"
        )
        return 1
    return 0


def _save(args, problem, res: SynthesisResult, source: str) -> None:
    if args.overrides:
        source += "".join(f" --set {o}" for o in args.overrides)
    try:
        save_design(
            args.save,
            res.L,
            overwrite=args.force,
            source=source,
            problem=problem.as_dict(),
            metrics={k: _finite_or_none(v) for k, v in res.metrics.as_dict().items()},
            notes=str(res.message),
        )
    except OSError as exc:
        raise ConfigError("--save", f"cannot write {args.save}: {exc.strerror}") from exc
    except ConfigError as exc:
        raise ConfigError("--save", exc.message) from exc


def _schedule_grid(text: str) -> np.ndarray:
    parts = text.split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise ConfigError("--schedule", f"expected START:STOP:STEP in Hz, got {text!r}") from None
    if not (0 < start < stop and step > 0) or (stop - start) / step > 1000:
        raise ConfigError(
            "--schedule",
            f"expected 0 < START < STOP and 0 < STEP (at most 1000 points), got {text!r}",
        )
    n = math.floor((stop - start) / step + 1e-9) + 1
    return np.round(start + step * np.arange(n), 9)


def _check_schedule_points(problem, grid: np.ndarray, text: str) -> None:
    """Refuse, before any synthesis, a grid point no design can serve, naming it.

    A reference line must lie below the Nyquist frequency of the loop that runs the gain
    (the problem's ``sampled.dt``, else the simulator's 1 ms: a scenario refuses a line at
    or above it), and the internal model with its mode at the point must keep the
    detectability of (17) that every observer gain needs (a point on another mode, or so
    fast that the plant's output no longer shows it, loses it).
    """
    from dob_env.errors import DobEnvError
    from dob_env.model.observer import AugmentedSystem
    from dob_env.synthesis.problem import SAMPLED_REPORT_DT
    from dob_env.synthesis.schedule import with_reference_mode

    dt = problem.sampled.dt if problem.sampled is not None else SAMPLED_REPORT_DT
    nyquist = 0.5 / dt
    for f in grid:
        where = f"the point {f:g} Hz of {text}"
        if f >= nyquist:
            raise ConfigError(
                "--schedule",
                f"{where} is at or above the Nyquist frequency {nyquist:g} Hz of the {dt:g} s loop",
            )
        try:
            AugmentedSystem(problem.plant, with_reference_mode(problem.exo, float(f)))
        except DobEnvError as exc:
            raise ConfigError("--schedule", f"{where}: {exc}") from exc


def _run_schedule(args: argparse.Namespace, problem, progress: bool) -> int:
    """``dob synth --schedule``: one design per reference frequency, then the file."""
    if args.method != "nlp":
        raise ConfigError("--method", "a schedule is synthesized by the nlp method")
    grid = _schedule_grid(args.schedule)
    _check_schedule_points(problem, grid, args.schedule)
    if args.fallback is not None:
        load_design(args.fallback)  # fail now, not after the schedule
    warm = None if args.warm_start is None else load_schedule(args.warm_start)
    try:
        sch = synthesize_schedule(problem, grid, progress=progress, warm_start=warm)
    except ConfigError as exc:
        if exc.field == "warm_start":
            raise ConfigError("--warm-start", exc.message) from exc
        if exc.field != "schedule":
            raise
        raise ConfigError("--schedule", exc.message) from exc
    if args.fallback is not None:
        sch = ReferenceSchedule(sch.problem, sch.freqs_hz, sch.coords, sch.metrics, args.fallback)
    if args.save is not None:
        source = f"dob synth --config {args.config} --schedule {args.schedule}"
        if args.fallback:
            source += f" --fallback {args.fallback}"
        if args.warm_start:
            source += f" --warm-start {args.warm_start}"
        source += "".join(f" --set {o}" for o in args.overrides)
        try:
            save_schedule(args.save, sch, source=source, overwrite=args.force, field="--save")
        except OSError as exc:
            raise ConfigError("--save", f"cannot write {args.save}: {exc.strerror}") from exc
    if args.json:
        print(json.dumps({"freqs_hz": list(sch.freqs_hz), "metrics": list(sch.metrics)}))
    else:
        print(f"dob synth --schedule: {len(sch.freqs_hz)} designs")
        print(f"  {'f_ref [Hz]':>10s} {'(38)':>8s} {'(24b)':>8s} {'(24b) sampled':>14s} "
              f"{'as run':>8s} {'(24c)':>8s} {'(24d)':>8s} {'max|λ| [Hz]':>12s}")  # fmt: skip
        for m in sch.metrics:
            print(
                f"  {m['freq_hz']:10.4g} {m['band_objective']:8.4f} {m['wu_t']:8.4f} "
                f"{m['wu_t_sampled']:14.4f} {m['wu_t_sampled_as_run']:8.4f} {m['wp_s']:8.4f} "
                f"{m['max_re_eig']:8.3f} {m['max_abs_eig'] / (2 * math.pi):12.2f}"
                + (f"  {m['design']}" if "design" in m else "")
            )
        if args.save:
            print(f"  wrote {args.save}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run ``dob synth``; exit status 0 if the design is feasible, 1 if not.

    With ``--method all``: 0 if at least one method's design is feasible, 1 if none is.
    """
    if args.plot is not None:
        check_plot_path(args.plot)
    problem = load_problem(args.config, args.overrides)
    for flag, path in (("--save", args.save), ("--plot", args.plot)):
        if path is not None:  # fail now, not after the synthesis
            check_writable(Path(path).parent, field=flag)
    if args.save is not None:  # a design file is never replaced unasked (e.g. a shipped one)
        check_new_file(args.save, field="--save", force=args.force)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    if args.schedule is not None:
        return _run_schedule(args, problem, progress)
    if args.method == "all":
        return _run_all(args, problem, progress)
    options = parse_method_options(args.method_options, [args.method])
    source = f"dob synth --config {args.config} --method {args.method}"
    if args.warm_start is not None:
        if args.method != "nlp":
            raise ConfigError("--warm-start", "a warm start is for the nlp method")
        if is_schedule(args.warm_start):
            raise ConfigError("--warm-start", "a gain schedule warm-starts only a --schedule")
        x0 = load_design(args.warm_start)
        options.setdefault("nlp", {}).update(x0=x0, from_x0_only=True)
        source += f" --warm-start {args.warm_start}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SynthesisWarning)  # reported below, in one line
        res = synthesize(problem, args.method, progress=progress, **options.get(args.method, {}))
    if not res.success:
        sys.stderr.write(f"dob synth: warning: {res.message}\n")
    if args.save is not None:
        _save(args, problem, res, source)
    written = []
    if args.plot is not None:
        try:
            written = plot_result(res, args.plot)
        except OSError as exc:
            raise ConfigError("--plot", f"cannot write {args.plot}: {exc.strerror}") from exc
    if args.json:
        print(json.dumps(result_json(res)))
    else:
        print(_table(res, evaluate_gain(problem, res.L0)))
        for p in ([args.save] if args.save else []) + written:
            print(f"  wrote {p}")
    return 0 if res.success else 1
