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

import yaml

from dob_env.analysis.loop import DesignMetrics
from dob_env.designs import is_schedule, load_design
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
)
from dob_env.synthesis.registry import available_methods, synthesize
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning
from dob_env.synthesis.schedule import (
    save_schedule,
)
from train.cli.flags import named_by_flags
from train.io.figures import check_plot_path
from train.synth.outputs import all_json, plot_methods, plot_result, result_json, save_result
from train.synth.schedule import synthesize_reference_schedule

__all__ = ["add_arguments", "parse_method_options", "run"]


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


def parse_method_options(items, methods) -> dict[str, dict]:
    """``["global.runs=2", ...]`` -> ``{"global": {"runs": 2}}`` (values parsed as YAML).

    Raises
    ------
    ConfigError
        For a malformed item, a method not in ``methods``, or an ``nlp`` option (``nlp``
        reads its options from the config's ``solver`` section).
    """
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


def _run_schedule(args: argparse.Namespace, problem, progress: bool) -> int:
    """``dob synth --schedule``: one design per reference frequency, then the file."""
    if args.method != "nlp":
        raise ConfigError("--method", "a schedule is synthesized by the nlp method")
    sch = synthesize_reference_schedule(
        problem,
        args.schedule,
        progress=progress,
        warm_start=args.warm_start,
        fallback=args.fallback,
    )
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


def _save(args, problem, res: SynthesisResult, source: str) -> None:
    if args.overrides:
        source += "".join(f" --set {o}" for o in args.overrides)
    save_result(args.save, problem, res, source, overwrite=args.force)


def run(args: argparse.Namespace) -> int:
    """Run ``dob synth``; exit status 0 if the design is feasible, 1 if not.

    With ``--method all``: 0 if at least one method's design is feasible, 1 if none is.
    """
    with named_by_flags(
        plot="--plot", save="--save", schedule="--schedule", warm_start="--warm-start"
    ):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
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
