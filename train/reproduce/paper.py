"""Every number the paper prints, set beside ours, with figures 5-10 (``dob reproduce``).

The report (``DIR/report.md``) is one table: the paper's value, ours, a verdict, and for
every mismatch the evidence of why. Paper values come from ``configs/paper_values.yaml``
and are only ever *compared with*; every "ours" value is computed here by the library.

Examples
--------
``dob reproduce --out out/reproduce``
``dob reproduce --out out/reproduce --design nlp`` (use the stored design, skip synthesis)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np

from dob_env.analysis.hinf import gain_crossings, peak_gain
from dob_env.analysis.loop import DesignMetrics, LoopModel, cutoff_frequency
from dob_env.config import read_yaml
from dob_env.designs import CONFIG_DIR, L0_POLES, load_design
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import SimulationResult, extract_w2, simulate
from dob_env.synthesis.compare import compare_methods, format_cell, paper_columns, table1_rows
from dob_env.synthesis.problem import load_problem, loop_model
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisResult
from dob_env.units import TWO_PI
from train.io.figures import save_figure

__all__ = [
    "DESIGNS",
    "Report",
    "Row",
    "build_report",
    "format_value",
    "report_markdown",
    "verdict",
    "write_plots",
]


PAPER_VALUES = CONFIG_DIR / "paper_values.yaml"
PROBLEM = CONFIG_DIR / "synthesis" / "paper.yaml"
#: Our designs: key -> (problem file, stored design name, report label).
DESIGNS = {
    "free": (CONFIG_DIR / "synthesis" / "paper.yaml", "nlp", "ours, printed (38)"),
    "impl": (
        CONFIG_DIR / "synthesis" / "paper_implementable.yaml",
        "nlp_implementable",
        "ours, |λ| ≤ 2π·40",
    ),
    "robust": (CONFIG_DIR / "synthesis" / "paper_robust.yaml", "nlp_robust", "ours, |λ| ≤ 2π·20"),
}


# --------------------------------------------------------------------------- verdicts
def _sig_digits(x: float) -> int:
    """Significant digits of a printed number (trailing zeros of integers not counted)."""
    if x == 0:
        return 1
    mant = f"{abs(x):.12e}".split("e")[0].replace(".", "").rstrip("0")
    return max(1, len(mant))


def verdict(paper: float, ours: float) -> str:
    """``match`` if ``ours`` equals ``paper`` to its printed digits (+-1 in the last one),
    ``close`` if within 5 %, else ``differs``."""
    if not (math.isfinite(paper) and math.isfinite(ours)):
        return "differs"
    if paper == 0:
        return "match" if abs(ours) < 1e-12 else "differs"
    exp = math.floor(math.log10(abs(paper)))
    unit = 10.0 ** (exp - _sig_digits(paper) + 1)
    if abs(ours - paper) <= unit * (1 + 1e-9):
        return "match"
    if abs(ours - paper) <= 0.05 * abs(paper):
        return "close"
    return "differs"


@dataclass
class Row:
    """One line of the report: a quantity, the paper's value, ours, a verdict, a note."""

    quantity: str
    paper: float | None
    ours: float
    designs: dict[str, float | None] = field(default_factory=dict)
    note: str = ""
    verdict: str = field(default="")

    def __post_init__(self) -> None:
        if not self.verdict:
            self.verdict = "—" if self.paper is None else verdict(self.paper, self.ours)


def format_value(x: float | None) -> str:
    if x is None:
        return "—"
    if not math.isfinite(x):
        return str(x)
    if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-3):
        return f"{x:.4e}"
    return f"{x:.5g}"


# --------------------------------------------------------------------------- evidence
def _rounding_spread(loop: LoopModel, L: np.ndarray, band_hz, n: int = 200) -> dict:
    """Range of each metric when ``L`` moves within half a unit of its printed last digit."""
    half = np.array(
        [0.5 * 10.0 ** (math.floor(math.log10(abs(x))) - _sig_digits(x) + 1) for x in L]
    )
    rng = np.random.default_rng(0)
    vals = {"wu_t": [], "wp_s": [], "band_objective": [], "cutoff_hz": []}
    for _ in range(n):
        m = loop.metrics(L + rng.uniform(-1.0, 1.0, L.size) * half, band_hz)
        for k in vals:
            vals[k].append(getattr(m, k))
    return {k: (float(np.min(v)), float(np.max(v))) for k, v in vals.items()}


def _grid_peak(sys, w: np.ndarray) -> float:
    return float(np.max(np.abs(ct.frequency_response(sys, w).magnitude.ravel())))


@dataclass
class Evidence:
    """Independent checks that explain the mismatches (all computed, none assumed)."""

    spread: dict
    grid_wu_t: float
    grid_wp_s: float
    out_of_band_peak: float
    q39_wu_t: float
    q39_wp_s: float
    q39_band: float
    q39_cutoff_hz: float
    q39_at_13hz: float
    q39_crossings_hz: list


def _evidence(loop: LoopModel, L_paper: np.ndarray, paper: dict, band_hz) -> Evidence:
    w = np.geomspace(1e-3, 1e5, 100_001)
    wu = loop.Wu
    grid_wu_t = wu * _grid_peak(loop.T(L_paper), w)
    grid_wp_s = _grid_peak(loop.Wp_S(L_paper), w)
    lo, hi = TWO_PI * band_hz[0], TWO_PI * band_hz[1]
    outside = np.concatenate([w[w < lo], w[w > hi]])
    out_peak = _grid_peak(loop.Wp_S(L_paper), outside)
    # The paper's own (39), read from its printed coefficients, evaluated by the same code.
    q39 = ct.tf2ss(ct.tf(paper["Q_num"], paper["Q_den"]))
    one_minus = ct.ss(q39.A, q39.B, -q39.C, 1.0 - q39.D)
    t39 = 1.0 - loop.S0 * one_minus
    wp39 = loop.Wp * one_minus
    return Evidence(
        spread=_rounding_spread(loop, L_paper, band_hz),
        grid_wu_t=grid_wu_t,
        grid_wp_s=grid_wp_s,
        out_of_band_peak=out_peak,
        q39_wu_t=wu * peak_gain(t39).value,
        q39_wp_s=peak_gain(wp39).value,
        q39_band=peak_gain(wp39, (lo, hi)).value,
        q39_cutoff_hz=cutoff_frequency(q39) / TWO_PI,
        q39_at_13hz=float(abs(ct.evalfr(q39, 2j * math.pi * 13.0))),
        q39_crossings_hz=[float(x / TWO_PI) for x in gain_crossings(q39, 1 / math.sqrt(2))],
    )


# --------------------------------------------------------------------------- the report
@dataclass
class Report:
    """Everything ``dob reproduce`` computed."""

    rows: list[Row]
    designs: dict[str, np.ndarray]
    metrics: dict[str, DesignMetrics]
    results: dict[str, SynthesisResult]
    methods: list
    method_notes: dict
    evidence: Evidence
    sims: dict
    seconds: float


def _tf_coeffs(sys) -> tuple[np.ndarray, np.ndarray]:
    tf = ct.tf(sys)
    num = np.atleast_1d(np.squeeze(tf.num[0][0]))
    den = np.atleast_1d(np.squeeze(tf.den[0][0]))
    num, den = num / den[0], den / den[0]
    # Drop leading numerator terms that are round-off (|c| << the rest).
    scale = np.max(np.abs(num))
    while num.size > 1 and abs(num[0]) < 1e-9 * scale:
        num = num[1:]
    return num, den


def _rms_prefix(res: SimulationResult, t_end: float) -> float:
    mask = res.t <= t_end + 1e-12
    return float(np.sqrt(np.mean(res.e_true[mask] ** 2)))


def build_report(
    stored: bool = False, progress: bool = True, methods: list[str] | None = None
) -> Report:
    """Compute every row of the reproduction (see the module docstring).

    Parameters
    ----------
    stored : bool
        Use ``configs/designs/nlp.yaml`` and ``nlp_implementable.yaml`` instead of
        synthesizing both designs now.
    progress : bool
        Show synthesis progress bars.
    methods : list of str, optional
        Synthesis methods to compare on the printed problem (Table 1 in full); none if
        empty or ``None``.
    """
    t0 = time.perf_counter()
    paper = read_yaml(PAPER_VALUES, "paper_values")
    problem = load_problem(PROBLEM)
    loop = loop_model(problem)
    aug = loop.aug
    band = problem.band_hz
    L0 = aug.place(L0_POLES)
    L_paper = load_design("paper")
    results: dict[str, SynthesisResult] = {}
    designs: dict[str, np.ndarray] = {}
    for key, (path, stored_name, _) in DESIGNS.items():
        if stored:
            designs[key] = load_design(stored_name)
        else:
            results[key] = synthesize(load_problem(path), "nlp", progress=progress)
            designs[key] = results[key].L
    metrics = {
        k: loop.metrics(L, band, gamma=problem.gamma, sigma_s=problem.sigma_s)
        for k, L in designs.items()
    }
    m_paper = loop.metrics(L_paper, band, gamma=problem.gamma, sigma_s=problem.sigma_s)

    def per_design(attr: str) -> dict[str, float]:
        return {k: getattr(m, attr) for k, m in metrics.items()}

    ev = _evidence(loop, L_paper, paper, band)
    rows: list[Row] = []

    # L0 by pole placement.
    for i, (p, o) in enumerate(zip(paper["L0"], L0, strict=True)):
        rows.append(Row(f"L0[{i}] (pole placement, §5)", p, float(o), note="tf2ss realization"))

    # Q(s) of (39) from the paper's L.
    num, den = _tf_coeffs(aug.Q(L_paper))
    for i, (p, o) in enumerate(zip(paper["Q_num"], num, strict=True)):
        rows.append(Row(f"Q (39) numerator s^{len(num) - 1 - i}", p, float(o)))
    for i, (p, o) in enumerate(zip(paper["Q_den"], den, strict=True)):
        rows.append(Row(f"Q (39) denominator s^{len(den) - 1 - i}", p, float(o)))
    rows.append(Row("Q(0) (Theorem 1)", 1.0, m_paper.q_dc, per_design("q_dc")))

    sp = ev.spread
    crossings = ", ".join(f"{c:.3g}" for c in ev.q39_crossings_hz)
    rows.append(
        Row(
            "cut-off of Q [Hz] (last -3 dB crossing)",
            paper["cutoff_hz"],
            m_paper.cutoff_hz,
            per_design("cutoff_hz"),
            note=(
                f"the paper's own (39) gives {ev.q39_cutoff_hz:.3g} Hz and |Q(j 2π 13)| = "
                f"{ev.q39_at_13hz:.3f} (above 0 dB), so 13 Hz is not a -3 dB point of (39); "
                f"|Q| = 1/√2 at {crossings} Hz (it dips below -3 dB between the first two, "
                "a notch from its right-half-plane zeros near 1.9 Hz)"
            ),
        )
    )
    t1 = paper["table1"]
    rows.append(
        Row(
            "‖Wu T‖∞ (24b), Table 1 NLP",
            t1["wu_t"],
            m_paper.wu_t,
            per_design("wu_t"),
            note=(
                f"paper's L violates (24b) here; a 1e5-point grid gives {ev.grid_wu_t:.4f}, "
                f"rounding L within its printed digits gives [{sp['wu_t'][0]:.4f}, "
                f"{sp['wu_t'][1]:.4f}], the printed (39) gives {ev.q39_wu_t:.4f}; the paper "
                "itself prints 0.986 (Table 1) and 0.987 (§5.1)"
            ),
        )
    )
    rows.append(
        Row(
            "‖Wp(1-Q)‖∞ (24c), Table 1 NLP",
            t1["wp_s"],
            m_paper.wp_s,
            per_design("wp_s"),
            note=(
                f"grid {ev.grid_wp_s:.4f}; rounding range [{sp['wp_s'][0]:.4f}, "
                f"{sp['wp_s'][1]:.4f}]; printed (39) gives {ev.q39_wp_s:.4f}"
            ),
        )
    )
    rows.append(
        Row(
            "max Re λ(Ã - LC̃) (24d), Table 1 NLP",
            t1["max_re_eig"],
            m_paper.max_re_eig,
            per_design("max_re_eig"),
        )
    )
    rows.append(
        Row(
            "objective (38): band peak of |Wp(1-Q)|",
            paper["objective"],
            m_paper.band_objective,
            per_design("band_objective"),
            note=(
                f"paper is not self-consistent: objective 0.36 < ‖Wp(1-Q)‖∞ = 1.48 needs the "
                f"global peak outside {band[0]}-{band[1]} Hz, but outside the band the peak "
                f"is {ev.out_of_band_peak:.4f} and inside it is "
                f"{m_paper.band_objective:.4f} (at {m_paper.band_peak_hz:.3g} Hz); "
                f"printed (39) gives {ev.q39_band:.4f}; rounding range "
                f"[{sp['band_objective'][0]:.4f}, {sp['band_objective'][1]:.4f}]"
            ),
        )
    )

    # Closed-loop RMS of e, §5.2 (the paper simulates with its own L, i.e. Q of (39)).
    sims = {}
    for case in ("case1", "case2"):
        sc = load_scenario(case)
        runs = {"dob": simulate(sc, L_paper), "none": simulate(sc, None)}
        for key, L in designs.items():
            runs[key] = simulate(sc, L)
        runs["w2"] = extract_w2(sc, L_paper)
        runs["w2_robust"] = extract_w2(sc, designs["robust"])
        sims[case] = runs
        spans = [2.0, 4.0, 6.0, 8.0, sc.duration]
        label_case = case.replace("case", "Case ")
        for key, label in (("dob", "with DOB"), ("none", "without DOB")):
            res = runs[key]
            pref = [_rms_prefix(res, t) for t in spans]
            note = (
                f"over [0, {sc.duration:g}] s (the paper states no duration); RMS over "
                f"[0, T] for T = {', '.join(f'{t:g}' for t in spans)} s: "
                f"{', '.join(f'{p:.4f}' for p in pref)}"
            )
            if key == "dob" and runs["free"].diverged:
                note += (
                    "; our unbounded design (kHz observer poles) diverges in the 1 kHz "
                    "sampled loop, which is why the implementability bound exists"
                )
            rows.append(
                Row(
                    f"RMS e, {label_case} {label}",
                    paper["rms"][case][key],
                    res.rms_e,
                    {k: runs[k].rms_e for k in designs} if key == "dob" else {},
                    note=note,
                )
            )
        none = runs["none"].rms_e
        rows.append(
            Row(
                f"RMS ratio with/without DOB, {label_case}",
                round(paper["rms"][case]["dob"] / paper["rms"][case]["none"], 3),
                runs["dob"].rms_e / none,
                {k: runs[k].rms_e / none for k in designs},
                note="paper column computed from its two printed RMS values",
            )
        )
    method_results, method_notes = [], {}
    if methods:
        method_results = compare_methods(problem, methods, progress, notes=method_notes)
    return Report(
        rows=rows,
        designs=designs,
        metrics=metrics,
        results=results,
        methods=method_results,
        method_notes=method_notes,
        evidence=ev,
        sims=sims,
        seconds=time.perf_counter() - t0,
    )


# --------------------------------------------------------------------------- output
def report_markdown(rep: Report) -> str:
    lines = [
        "# Reproduction of El-Shaer & Bajodah, *Robust disturbance rejection ... using DOBs*",
        "",
        "Generated by `dob reproduce`. *paper* is the printed value; *ours (paper's L)* is "
        "our computation for the paper's printed design (L of §5.1, or L0, or Q of (39)); "
        "*our design* is the same quantity for our NLP synthesis of (38). A verdict "
        "`match` means equal to the printed digits (±1 in the last); `close` within 5 %.",
        "",
        "| quantity | paper | ours (paper's L) | "
        + " | ".join(label.replace("|", "\\|") for _, _, label in DESIGNS.values())
        + " | verdict | why / evidence |",
        "|---|---|---|" + "---|" * len(DESIGNS) + "---|---|",
    ]
    for r in rep.rows:
        q, note = r.quantity.replace("|", "\\|"), r.note.replace("|", "\\|")
        lines.append(
            f"| {q} | {format_value(r.paper)} | {format_value(r.ours)} | "
            + " | ".join(format_value(r.designs.get(k)) for k in DESIGNS)
            + f" | {r.verdict} | {note} |"
        )
    titles = {
        "free": "printed problem (38)",
        "impl": "with the implementability bound |λ| ≤ 2π·40 rad/s",
        "robust": "with the sensor-robust bound |λ| ≤ 2π·20 rad/s (the envs' default)",
    }
    for key, L in rep.designs.items():
        lines += [
            "",
            f"## Our design, {titles[key]}",
            "",
            f"L = {[float(f'{x:.8g}') for x in L]} (tf2ss realization)",
            "",
        ]
        res = rep.results.get(key)
        if res is not None:
            lines += [
                f"- synthesis: objective {res.objective:.6g}, feasible {res.feasible}, "
                f"{res.iterations} iterations on the returned path, {res.seconds:.1f} s",
                f"- bound on max |λ|: {res.problem.max_pole_magnitude}",
                f"- {res.message}",
                "",
            ]
        lines += ["| metric | value |", "|---|---|"]
        for k, v in rep.metrics[key].as_dict().items():
            lines.append(f"| {k} | {v:.6g} |" if isinstance(v, float) else f"| {k} | {v} |")
    if rep.methods:
        trows = table1_rows(rep.methods, paper_columns(rep.methods[0].problem))
        ours = list(trows[0]["ours"])
        paper_cols = list(trows[0]["paper"])
        lines += [
            "",
            "## Table 1 in full: every synthesis method on the printed problem (38)",
            "",
            "| quantity | "
            + " | ".join(f"{m} (ours)" for m in ours)
            + "".join(f" | {c}" for c in paper_cols)
            + " |",
            "|---|" + "---|" * (len(ours) + len(paper_cols)),
        ]
        for tr in trows:
            cells = [format_cell(tr["ours"][m]) for m in ours]
            cells += [format_cell(tr["paper"][c]) for c in paper_cols]
            label = tr["quantity"].replace("|", "\\|")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
        for res in rep.methods:
            msg = res.message.replace("|", "\\|")
            lines.append(f"- {res.method}: {msg}")
        for name, why in rep.method_notes.items():
            lines.append(f"- {name}: skipped or failed: {why}")
    lines += [
        "",
        "## Notes on the paper",
        "",
        "- (36) prints the second row of A_w as [0 1 0]; that matrix has eigenvalues "
        "{0, 1, -2ζω_w} (one unstable, none at ±jω_w). It must be [0 0 1] (a resonant "
        "mode in companion form); dob-env uses the latter.",
        "- (29) drops the factor 1/(ml²) on k, b and T_dist compared with (25); dob-env "
        "implements (25).",
        "- The text after Theorem 1 swaps the labels (Q1)/(Q2), and §1 writes the DC "
        "constraint as Q(0) = 0 where Theorem 1 gives Q(0) = 1.",
        "- The printed problem (38) has no minimizer: scaling every observer pole up lowers "
        "the objective while (24b)-(24d) stay satisfied, so the infimum 0 is approached only "
        "as the observer bandwidth goes to infinity (our `nlp` design stops at the 2π·1 kHz "
        "safeguard and diverges in a 1 kHz sampled loop). Hence the implementability bounds.",
        "- (37) with 0.8ζ above 1.5ζ is a notch of depth 0.8/1.5 at ω_w, not a peak: the "
        "weight relaxes the demand on 1 - Q at the disturbance frequency.",
        "",
        "## Figures",
        "",
        "fig5_objective.png (synthesis history), fig6_bode.png (1/Wp and 1-Q), "
        "fig7/fig9_case*_error.png (tracking error), fig8/fig10_case*_w2.png (T_dist, ŵ2).",
        "",
        f"Computed in {rep.seconds:.1f} s.",
        "",
    ]
    return "\n".join(lines)


def _save(fig, path: Path) -> Path:
    """Write ``fig`` as a PNG (atomically) and close it."""
    fig.tight_layout()
    return save_figure(fig, path, dpi=120, field="out")


def write_plots(rep: Report, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    problem = load_problem(PROBLEM)
    loop = loop_model(problem)
    paths = []
    if rep.results:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for key, res in rep.results.items():
            h = res.history["objective"]
            ax.semilogy(np.arange(len(h)), h, marker=".", label=key)
        ax.legend(fontsize=8)
        ax.set_xlabel("iteration")
        ax.set_ylabel("band peak |Wp(1-Q)|")
        ax.set_title("Fig. 5: evolution of the objective (ours)")
        ax.grid(True, which="both", alpha=0.3)
        paths.append(_save(fig, out / "fig5_objective.png"))

    w = np.geomspace(0.05, 1e4, 4000)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    mag = lambda sys: np.abs(ct.frequency_response(sys, w).magnitude.ravel())  # noqa: E731
    ax.loglog(w / TWO_PI, 1.0 / mag(loop.Wp), "k-.", label="1/Wp")
    ax.loglog(w / TWO_PI, mag(loop.one_minus_Q(loop.aug.place(L0_POLES))), "--", label="1-Q, L0")
    ax.loglog(w / TWO_PI, mag(loop.one_minus_Q(load_design("paper"))), label="1-Q, paper L")
    for key, (_, _, label) in DESIGNS.items():
        ax.loglog(w / TWO_PI, mag(loop.one_minus_Q(rep.designs[key])), label=f"1-Q, {label}")
    ax.axvspan(*problem.band_hz, color="0.9", zorder=0, label="objective band")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("magnitude")
    ax.set_title("Fig. 6: 1/Wp and 1-Q")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    paths.append(_save(fig, out / "fig6_bode.png"))

    for case, (fe, fw) in (("case1", (7, 8)), ("case2", (9, 10))):
        s = rep.sims[case]
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(s["none"].t, s["none"].e_true, "--", lw=0.8, label="without DOB")
        ax.plot(s["dob"].t, s["dob"].e_true, lw=0.8, label="DOB, paper L")
        ax.plot(s["robust"].t, s["robust"].e_true, lw=0.8, label=f"DOB, {DESIGNS['robust'][2]}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("e = y_ref - y [rad]")
        ax.set_title(f"Fig. {fe}: {case}, tracking error")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out / f"fig{fe}_{case}_error.png"))

        w2 = s["w2"]
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(w2.t, w2.t_dist, "-.", lw=0.8, label="T_dist")
        ax.plot(w2.t, w2.w_hat2, lw=0.8, label="ŵ2, paper L")
        ax.plot(w2.t, s["w2_robust"].w_hat2, lw=0.8, alpha=0.8, label=f"ŵ2, {DESIGNS['robust'][2]}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("torque [N m]")
        ax.set_title(f"Fig. {fw}: {case}, T_dist and ŵ2 = ŵ - ŵ1")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out / f"fig{fw}_{case}_w2.png"))
    return paths
