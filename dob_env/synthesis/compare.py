"""Every synthesis method on one problem: Table 1 with a column per method, and the trade-off.

``compare_methods`` runs the methods of :func:`dob_env.synthesis.registry.synthesize` on one problem;
``table1_rows`` / ``format_table1`` lay their results out as Table 1 of the paper, beside the
paper's three printed columns when the problem is the paper's; ``tradeoff_curve`` sweeps the
implementability bound on the observer poles.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dob_env.config import read_yaml
from dob_env.errors import ConfigError, DobEnvError
from dob_env.resources import resolve_config
from dob_env.synthesis.problem import (
    SynthesisProblem,
    check_necessary_conditions,
    sampled_spectral_radius,
)
from dob_env.synthesis.registry import LAZY_METHODS, METHODS, available_methods, synthesize
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning

__all__ = [
    "ALL_METHODS",
    "MethodSkippedWarning",
    "compare_methods",
    "format_cell",
    "format_table1",
    "is_paper_problem",
    "paper_columns",
    "runnable_methods",
    "table1_rows",
    "tradeoff_curve",
]

#: Methods of ``--method all``, in column order.
ALL_METHODS: tuple[str, ...] = ("nlp", "sdp", "nonsmooth", "global")

#: The paper's columns of Table 1 (keys of ``configs/paper_values.yaml``).
_PAPER_COLUMNS = (
    ("paper NLP", "table1"),
    ("paper SDP", "table1_sdp"),
    ("paper hinfstruct", "table1_nonsmooth"),
)


class MethodSkippedWarning(UserWarning):
    """A method of the comparison is not installed or failed; the others still ran."""


# --------------------------------------------------------------------------- running


def runnable_methods(methods: Sequence[str] | None = None) -> tuple[list[str], dict[str, str]]:
    """Split ``methods`` (default :data:`ALL_METHODS`) into importable ones and skipped ones.

    Returns ``(names, skipped)`` where ``skipped`` maps a name to the reason (e.g. the
    module of a built-in lazy method is not installed yet).

    Raises
    ------
    ConfigError
        For a name that is no method at all.
    """
    names = list(ALL_METHODS if methods is None else methods)
    ok, skipped = [], {}
    for name in names:
        if name in METHODS:
            ok.append(name)
        elif name in LAZY_METHODS:
            module, func = LAZY_METHODS[name].split(":")
            try:
                getattr(importlib.import_module(module), func)
            except ModuleNotFoundError as exc:
                skipped[name] = f"not available ({exc.name} is not installed)"
                continue
            except (ImportError, AttributeError) as exc:
                skipped[name] = f"not available ({exc})"
                continue
            ok.append(name)
        else:
            raise ConfigError(
                "method", f"unknown method {name!r}; available: {available_methods()}"
            )
    return ok, skipped


#: Option classes (``from_options`` validators) of the built-in methods, checked before any
#: method runs so that a typo is an error, not a failed column.
_OPTION_CLASSES = {
    "nonsmooth": "dob_env.synthesis.nonsmooth:NonsmoothOptions",
    "global": "dob_env.synthesis.global_search:GlobalOptions",
    "sdp": "dob_env.synthesis.sdp:SDPOptions",
}


def _validate_options(name: str, opts: dict) -> None:
    """Raise the method's own :class:`ConfigError` for a bad option, before running."""
    if name == "nlp" and opts:
        raise ConfigError(
            "options", "nlp takes its options from the problem's solver section (solver.KEY)"
        )
    target = _OPTION_CLASSES.get(name)
    if target is None:
        return
    module, cls = target.split(":")
    try:
        validator = getattr(importlib.import_module(module), cls).from_options
    except (ImportError, AttributeError):
        return  # the method validates when it runs
    validator(dict(opts))


def compare_methods(
    problem: SynthesisProblem,
    methods: Sequence[str] | None = None,
    progress: bool = False,
    *,
    options: dict[str, dict] | None = None,
    notes: dict[str, str] | None = None,
) -> list[SynthesisResult]:
    """Run each synthesis method on ``problem``; one :class:`SynthesisResult` per method run.

    Parameters
    ----------
    problem : SynthesisProblem
        The problem (24)/(38).
    methods : sequence of str, optional
        Method names, default :data:`ALL_METHODS`. A built-in method whose module is not
        importable (``sdp`` before it lands) is skipped with a note.
    progress : bool
        Progress bars (stderr).
    options : dict, optional
        Per-method keyword options, e.g. ``{"global": {"runs": 2}}``, validated before
        any method runs.
    notes : dict, optional
        Receives ``method -> reason`` for every skipped or failed method; without it each
        becomes a :class:`MethodSkippedWarning`.

    Returns
    -------
    list of SynthesisResult
        In the order of ``methods``, skipped ones left out. Infeasible results are kept
        (their ``message`` says which constraint fails).

    Raises
    ------
    ConfigError
        For an unknown method or option, or a problem that no gain can satisfy
        (:func:`check_necessary_conditions`). A method that raises one of dob-env's errors
        while running is reported as failed (in ``notes``) and the others still run.
    """
    check_necessary_conditions(problem)
    names, skipped = runnable_methods(methods)
    options = options or {}
    reject = set(options) - set(names) - set(skipped)
    if reject:
        raise ConfigError("options", f"options given for methods not compared: {sorted(reject)}")
    for name, opts in options.items():
        if name in names:
            _validate_options(name, opts)
    results = []
    for name in names:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SynthesisWarning)
            try:
                results.append(
                    synthesize(problem, name, progress=progress, **options.get(name, {}))
                )
            except DobEnvError as exc:
                skipped[name] = f"failed: {exc}"
    for name, why in skipped.items():
        if notes is not None:
            notes[name] = why
        else:
            warnings.warn(f"method {name}: {why}", MethodSkippedWarning, stacklevel=2)
    return results


# --------------------------------------------------------------------------- Table 1

#: Rows of the comparison: label, key (metrics field or result attribute).
_ROWS = (
    ("||Wu T||_inf      (24b) < 1", "wu_t"),
    ("||Wu T_d||_inf    (24b) on the 1 kHz loop", "wu_t_sampled"),
    ("||Wp(1-Q)||_inf   (24c) <= gamma", "wp_s"),
    ("max Re lambda     (24d) <= -sigma_S", "max_re_eig"),
    ("band objective    (38)", "band_objective"),
    ("max |lambda| [rad/s]", "max_abs_eig"),
    ("feasible (exact norms)", "feasible"),
    ("wall time [s]", "seconds"),
    ("iterations", "iterations"),
)


def is_paper_problem(problem: SynthesisProblem) -> bool:
    """Whether ``problem`` is §5.1's problem (solver options and pole bound aside)."""
    ref = SynthesisProblem(solver=problem.solver, max_pole_magnitude=problem.max_pole_magnitude)
    return problem == ref


def paper_columns(
    problem: SynthesisProblem, path: str | Path | None = None
) -> dict[str, dict] | None:
    """The paper's three Table 1 columns, or ``None`` when ``problem`` is not the paper's.

    Read from ``configs/paper_values.yaml`` (``table1``, ``table1_sdp``,
    ``table1_nonsmooth``, and the printed objective 0.36 for the NLP column): printed
    numbers, for comparison only; nothing is computed from them.
    """
    if not is_paper_problem(problem):
        return None
    values = read_yaml(
        resolve_config("", "paper_values" if path is None else path, field="paper_values"),
        "paper_values",
    )
    out = {}
    for label, key in _PAPER_COLUMNS:
        col = dict(values.get(key, {}))
        if key == "table1" and "objective" in values:
            col["band_objective"] = values["objective"]
        out[label] = col
    return out


def table1_rows(
    results: Sequence[SynthesisResult], paper: dict[str, dict] | None = None
) -> list[dict]:
    """Table 1 as rows: one column per result (by method) and, optionally, the paper's.

    Parameters
    ----------
    results : sequence of SynthesisResult
        E.g. from :func:`compare_methods`.
    paper : dict, optional
        Paper columns from :func:`paper_columns`.

    Returns
    -------
    list of dict
        ``{"quantity": label, "key": key, "ours": {method: value}, "paper": {column:
        value or None}}`` per row: the exact norms (24b), (24c), (24d), the band objective
        (38), the observer bandwidth, feasibility, wall time and iterations.
    """
    rows = []
    for label, key in _ROWS:
        ours = {}
        for res in results:
            if key in ("seconds", "iterations"):
                v = res[key]
            elif key == "feasible":
                v = bool(res.feasible)
            else:
                v = getattr(res.metrics, key)
            ours[res.method] = v
        row = {"quantity": label, "key": key, "ours": ours, "paper": {}}
        for col, vals in (paper or {}).items():
            row["paper"][col] = vals.get(key)
        rows.append(row)
    return rows


def format_cell(v) -> str:
    """One cell of :func:`format_table1`: ``-`` for none, yes/NO, an integer, or 4 digits."""
    if v is None:
        return "-"
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "NO"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.4g}"


def format_table1(rows: Sequence[dict], *, title: str = "") -> str:
    """Plain-text Table 1 from :func:`table1_rows` (our columns, then the paper's)."""
    if not rows:
        return title
    ours = list(rows[0]["ours"])
    paper = list(rows[0]["paper"])
    head = [f"{m} (ours)" for m in ours] + paper
    w0 = max(len(r["quantity"]) for r in rows) + 2
    widths = [max(12, len(h) + 2) for h in head]
    lines = [title] if title else []
    lines.append(" " * w0 + "".join(h.rjust(w) for h, w in zip(head, widths, strict=True)))
    for r in rows:
        cells = [format_cell(r["ours"][m]) for m in ours] + [
            format_cell(r["paper"][c]) for c in paper
        ]
        lines.append(
            r["quantity"].ljust(w0)
            + "".join(c.rjust(w) for c, w in zip(cells, widths, strict=True))
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- trade-off


def tradeoff_curve(
    problem: SynthesisProblem,
    bounds: Sequence[float | None],
    *,
    method: str = "nlp",
    dt: float = 1e-3,
    progress: bool = False,
    **options,
) -> list[dict]:
    """Objective against the implementability bound :math:`|\\lambda| \\le R` on the poles.

    Parameters
    ----------
    problem : SynthesisProblem
        Base problem; its ``max_pole_magnitude`` is replaced by each bound.
    bounds : sequence of float or None
        Bounds [rad/s]; ``None`` is the unbounded problem (numerical safeguard only).
    method : str
        Synthesis method for each point.
    dt : float
        Sample time [s] of the implementation check
        (:func:`dob_env.synthesis.problem.sampled_spectral_radius`, worst over the slope range).
    progress : bool
        Progress bar over the bounds.
    **options
        Passed to the method.

    Returns
    -------
    list of dict
        Per bound: ``bound``, ``objective``, ``wu_t``, ``wp_s``, ``max_abs_eig``,
        ``feasible``, ``spectral_radius`` (``< 1``: the ``1/dt`` Hz sampled loop is
        stable for every slope), ``seconds``, ``L``.
    """
    rows = []
    it = list(bounds)
    if progress:
        it = tqdm(it, desc=f"trade-off ({method})", unit="bound", leave=False)
    for b in it:
        p = dataclasses.replace(problem, max_pole_magnitude=None if b is None else float(b))
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SynthesisWarning)
            res = synthesize(p, method, **options)
        m = res.metrics
        rows.append(
            {
                "bound": None if b is None else float(b),
                "objective": float(res.objective),
                "wu_t": float(m.wu_t),
                "wp_s": float(m.wp_s),
                "max_abs_eig": float(m.max_abs_eig),
                "feasible": bool(res.feasible),
                "spectral_radius": float(sampled_spectral_radius(p, res.L, dt)),
                "seconds": time.perf_counter() - t0,
                "L": [float(v) for v in res.L],
            }
        )
    return rows
