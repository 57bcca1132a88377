"""The files of ``dob bench``: ``results.json``, ``results.csv``, ``report.md``, ``report.html``.

:func:`write_outputs` writes them and the PNGs (:mod:`train.bench.figures`) into one folder;
:func:`report_markdown` is the whole report: the verdict at a glance
(:mod:`train.bench.headline`), then the full tables under headers.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from dob_env.errors import ConfigError
from dob_env.files import atomic_path, write_text_atomic
from train.bench.aggregates import rliable_aggregates
from train.bench.certificates import DISK_MARGIN_RATIO_BAR
from train.bench.figures import write_figures
from train.bench.headline import (
    comparisons_markdown,
    format_estimate,
    headline,
    headline_markdown,
    scores_markdown,
)
from train.bench.html import report_html
from train.bench.summary import BenchResult, family_summary
from train.evaluation.columns import csv_header, csv_row
from train.evaluation.formatting import format_against, format_range

__all__ = [
    "aggregates_markdown",
    "certificate_markdown",
    "family_markdown",
    "report_markdown",
    "write_outputs",
]


def family_markdown(res: BenchResult) -> str:
    """The per-family tables and the summary (ratio to the family base, worst family)."""
    if not res.config.families:
        return ""
    summ = family_summary(res)
    base = res.config.family_base
    fams = [f.name for f in res.config.families]
    lines = [
        f"## Signal families (settled RMS e as a ratio to `{base}`, paired 95 % CI)",
        "",
        "| agent | " + " | ".join(fams) + " | worst family |",
        "|---" * (len(fams) + 2) + "|",
    ]
    for name, row in summ.items():
        cells = []
        for f in fams:
            c = row["families"].get(f)
            if c is None or c["ratio"] is None:
                if c is None or not c["rms"]:
                    cells.append("n/a")
                else:  # fewer than two episodes where both ran to the end: no paired ratio
                    cells.append(f"n/a (RMS {c['rms']:.4f}, {c['diverged']:.0%} div)")
                continue
            lo, hi = c["ratio_ci95"]
            div = f", {c['diverged']:.0%} div" if c["diverged"] else ""
            cells.append(f"{c['ratio']:.2f} [{lo:.2f}, {hi:.2f}]{div}")
        worst = row["worst"] or "-"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {worst} |")
    own_rows = [(n, r) for n, r in summ.items() if r.get("vs_base")]
    if own_rows:
        lines += [
            "",
            "Learned agents against their own classical base (ratio of settled RMS, paired "
            "95 % CI; the target is <= 1.1 on every family):",
            "",
            "| agent | base | " + " | ".join(fams) + " | worst family |",
            "|---" * (len(fams) + 3) + "|",
        ]
        for name, row in own_rows:
            cells = []
            for f in fams:
                c = row["vs_base"].get(f)
                if c is None or c["ratio"] is None:
                    cells.append("n/a")
                    continue
                lo, hi = c["ratio_ci95"]
                flag = " ✗" if c["ratio"] > 1.1 else ""
                cells.append(f"{c['ratio']:.2f} [{lo:.2f}, {hi:.2f}]{flag}")
            lines.append(
                f"| {name} | {row['base']} | "
                + " | ".join(cells)
                + f" | {row.get('worst_vs_base', '-')} |"
            )
    for fam in res.config.families:
        # the episodes that ran (--quick cuts them); several counts if the rows differ
        ran = sorted({r["episodes"] for r in res.results if r.get("family") == fam.name})
        if not ran:
            ran = [min(fam.episodes, res.config.quick.episodes) if res.quick else fam.episodes]
        lines += [
            "",
            f"### {fam.name} (`{fam.scenario}`, {'/'.join(map(str, ran))} episodes)",
            "",
            "| agent | settled RMS e [95 % CI] | diverged | HF power | HF RMS [N m] |",
            "|---|---|---|---|---|",
        ]
        for r in res.results:
            if r.get("family") != fam.name:
                continue
            m = r["metrics"]
            lines.append(
                f"| {r['agent']} | {_fmt(m['rms_e_settled'])} | {m['diverged_fraction']:.0%} | "
                f"{m['hf_power_fraction']:.2%} | {m['hf_rms_u']:.4f} |"
            )
    return "\n".join(lines)


def aggregates_markdown(res: BenchResult) -> str:
    """IQM over the families and the probability of improvement over the strongest row."""
    h = headline(res)
    learned = list(h["vs_strongest"])
    agg = rliable_aggregates(res, h["strongest"], learned)
    if not agg:
        return ""
    lines = [
        f"## Aggregates over the families (rliable; score = {res.config.family_base}'s settled "
        "RMS / the agent's, higher is better)",
        "",
        "| agent | IQM [95 % CI] | P(improvement over the strongest classical) [95 % CI] |",
        "|---|---|---|",
    ]
    for name, v in agg["iqm"].items():
        lo, hi = v["ci95"]
        p = agg["probability_of_improvement"].get(name)
        ptxt = "-"
        if p is not None and p["value"] is not None:
            ptxt = f"{p['value']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}] over {p['over']}"
        lines.append(f"| {name} | {v['value']:.3f} [{lo:.3f}, {hi:.3f}] | {ptxt} |")
    return "\n".join(lines)


def _fmt(entry) -> str:
    if entry is None:
        return "n/a"
    return format_estimate(entry.get("mean"), *entry["ci95"])


def certificate_markdown(res: BenchResult) -> str:
    """The certificate of every agent: margins of the loop with its policy beside the base's."""
    if not res.certificates:
        return ""
    lines = [
        "## Certificates: the loop each residual policy closes (`dob certify`)",
        "",
        "Linearized at θ = 0 without backlash, the policy at its median Jacobian along the "
        "case2 and test episodes (worst training seed of each figure): a local, linearized "
        "estimate, not a proof; the Lipschitz small-gain column is the proof, where it holds. "
        "Bars: disk margin ≥ 0.8× the base's, the K_N uncertainty set inside the stable range, "
        "no episode with a positive top Lyapunov exponent.",
        "",
        "| agent | status | disk margin: with policy / base | delay margin [samples]: with / "
        "base | stable K_N: with policy / base | episodes with λ > 0 | small gain | bars |",
        "|---|---|---|---|---|---|---|---|",
    ]

    for name, c in res.certificates.items():
        if c["status"] in ("not certifiable", "missing"):
            lines.append(f"| {name} | {c['status']}: {c['reason']} | | | | | | |")
            continue
        dm = "unstable" if c["disk_margin"] is None else f"{c['disk_margin']:.3f}"
        bdm = "-" if c["base_disk_margin"] is None else f"{c['base_disk_margin']:.3f}"
        ratio = c["disk_margin_ratio"]
        ratio = "" if ratio is None else f" ({format_against(ratio, DISK_MARGIN_RATIO_BAR)}×)"
        where = f"{c['status']} ({c['seeds']} seeds, {c['episodes']} episodes/distribution)"
        verdict = "✓" if c["meets_bars"] else "✗ " + "; ".join(c["failed"])
        lines.append(
            f"| {name} | {where} | {dm} / {bdm}{ratio} | {c['delay_margin_samples']} / "
            f"{c['base_delay_margin_samples']} | {format_range(c['stable_kn'], c['kn_set'])} / "
            f"{format_range(c['base_stable_kn'], c['kn_set'])} | "
            f"{c['positive_lyapunov_fraction']:.0%} of "
            f"{c['lyapunov_episodes']} | {'certified' if c['small_gain_certified'] else 'no'} | "
            f"{verdict} |"
        )
    return "\n".join(lines)


def write_outputs(res: BenchResult, out: str | Path) -> dict[str, Path]:
    """``results.json``, ``results.csv``, ``report.md``, ``report.html`` and the PNGs in ``out``."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("out", f"cannot create {out}: {exc.strerror}") from exc
    paths = {}
    p = out / "results.json"
    write_text_atomic(p, json.dumps(res.results, indent=1, allow_nan=False) + "\n", field="out")
    paths["json"] = p
    p = out / "results.csv"
    with atomic_path(p, field="out") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(csv_header())
        for r in res.results:
            w.writerow(csv_row(r))
    paths["csv"] = p
    paths.update(write_figures(res, out))
    text = report_markdown(res, paths)
    p = out / "report.md"
    write_text_atomic(p, text, field="out")
    paths["report"] = p
    p = out / "report.html"
    write_text_atomic(p, report_html(text, paths, title="dob bench"), field="out")
    paths["html"] = p
    return paths


def report_markdown(res: BenchResult, paths: dict[str, Path]) -> str:
    """The whole report: the verdict at a glance, then the full tables under headers."""
    cfg = res.config
    lines = [
        "# dob bench" + (" --quick" if res.quick else ""),
        "",
        f"{len(res.results)} evaluations in {res.seconds:.0f} s"
        + (f" ({res.resumed} of them read back from results.jsonl)" if res.resumed else "")
        + ". Every agent ran the same scenario "
        "draws and sensor-noise seeds (episode k of a scenario uses seed `seed + k`). Learned "
        "agents: the mean over their training seeds, with a two-level bootstrap CI (seeds, then "
        f"episodes). Total residual bounded by {cfg.residual_limit:g} N m for every agent.",
        "",
        "## Headline: who wins, by how much, is it safe",
        "",
        headline_markdown(res),
        "",
        "## Every agent on the headline scenarios: settled RMS tracking error [rad]",
        "",
        scores_markdown(res),
        "",
        "HF power: fraction of the residual action's power above 10 Hz (chattering), worst of "
        "the headline scenarios; HF RMS: the RMS of that part in N m (for agents on `two-dof` "
        "the action is the feedforward plus the correction, so the fraction is of a larger "
        "signal). At bound: fraction of samples whose total residual reached "
        "the bound. Robust metrics: Table 1's (24b)-(24d) of the agent's observer gain on the "
        "nominal loop (for gain agents the mean over episodes, and the fraction of episodes whose "
        "gain breaks one of them).",
        "",
        "## Paired comparisons (Δ: change of the settled RMS, negative: lower error)",
        "",
        comparisons_markdown(res) or "No learned agent to compare.",
        "",
        family_markdown(res),
        "",
        aggregates_markdown(res),
        "",
        certificate_markdown(res),
        "",
        "## Settled windows",
        "",
        "| scenario | settle [s] | measured transient, dob [s] | measured transient, two-dof [s] |",
        "|---|---|---|---|",
    ]
    for sc in cfg.scenarios:
        st = res.settling.get(sc.name, {})
        d, t = st.get("dob", math.nan), st.get("two-dof", math.nan)
        flag = (
            " (window starts before the measured transient ends)" if sc.settle < max(d, t) else ""
        )
        lines.append(f"| {sc.name} | {sc.settle:g}{flag} | {d:.2f} | {t:.2f} |")
    lines += [
        "",
        "Measured transient: the median over the episodes of the time after which the 0.5 s "
        "windowed RMS error stays below 1.5 times its median over the second half of the "
        "episode (`train.evaluation.stats.settling_time`).",
        "",
        "## All scenarios",
        "",
        "| agent | scenario | settled RMS e [95 % CI] | RMS e (whole) | CVaR10 | diverged | HF power |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res.results:
        if "sweep" in r or "family" in r:
            continue
        m = r["metrics"]
        cv = "-" if m["cvar10_rms_e_settled"] is None else f"{m['cvar10_rms_e_settled']:.4f}"
        lines.append(
            f"| {r['agent']} | {r['scenario']} | {_fmt(m['rms_e_settled'])} | {_fmt(m['rms_e'])} | "
            f"{cv} | {m['diverged_fraction']:.0%} | {m['hf_power_fraction']:.2%} |"
        )
    if res.skipped:
        lines += ["", "## Skipped agents", ""]
        lines += [f"- `{k}`: {v}" for k, v in res.skipped.items()]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" + "\n" for k, p in paths.items() if p.suffix == ".png"]
    return "\n".join(lines) + "\n"
