"""PNG figures of ``dob bench`` (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from train.bench.aggregates import write_profile_figure
from train.bench.config import check_name
from train.bench.summary import family_summary
from train.io.figures import save_figure

__all__ = ["write_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    return save_figure(fig, path, dpi=110, field="out")


def _named(out: Path, prefix: str, name: str) -> Path:
    """``out/<prefix>_<name>.png``, a suite entry's name checked again before it is a path."""
    return out / f"{prefix}_{check_name(f'{prefix} figure', name)}.png"


def _entries(results, **match):
    return [r for r in results if all(r.get(k) == v for k, v in match.items())]


def write_figures(res, out: Path) -> dict[str, Path]:
    """Write every figure the results allow; return ``{name: path}``."""
    plt = _plt()
    paths: dict[str, Path] = {}
    # 1. tracking error on case2
    if res.traces:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for name, (t, e) in res.traces.items():
            ax.plot(t, e, lw=0.8, label=name)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("e = y_ref − θ [rad]")
        ax.set_title("case2: tracking error")
        ax.legend()
        ax.grid(alpha=0.3)
        lim = max(np.max(np.abs(e[len(e) // 3 :])) for _, e in res.traces.values())
        ax.set_ylim(-2.5 * lim, 2.5 * lim)
        paths["case2_error"] = _save(fig, out / "case2_tracking_error.png")
    # 2. sweeps
    sweeps = {}
    for r in res.results:
        if "sweep" in r:
            sweeps.setdefault(r["sweep"]["name"], []).append(r)
    for sname, rows in sweeps.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        agents = list(dict.fromkeys(r["agent"] for r in rows))
        for a in agents:
            pts = sorted(
                (r["sweep"]["value"], r["metrics"]["rms_e_settled"])
                for r in rows
                if r["agent"] == a
            )
            x = np.array([p[0] for p in pts])
            y = np.array([np.nan if p[1]["mean"] is None else p[1]["mean"] for p in pts])
            lo = np.array([np.nan if p[1]["ci95"][0] is None else p[1]["ci95"][0] for p in pts])
            hi = np.array([np.nan if p[1]["ci95"][1] is None else p[1]["ci95"][1] for p in pts])
            (line,) = ax.plot(x, y, marker="o", ms=3, label=a)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.12)
        key = rows[0]["sweep"]["key"]
        ax.set_xlabel(key)
        ax.set_ylabel("settled RMS e [rad]")
        ax.set_yscale("log")
        ax.set_title(f"sweep of {key} ({rows[0]['source']} draws, 95 % CI)")
        if key == "disturbance.freq_hz":
            ax.axvline(5.0, color="k", lw=0.6, ls=":")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3, which="both")
        paths[f"sweep_{sname}"] = _save(fig, _named(out, "sweep", sname))
    # 3. bars with CIs on the last headline scenario (test)
    for sc in res.config.headline:
        rows = [
            r
            for r in _entries(res.results, scenario=sc)
            if r["metrics"]["rms_e_settled"]["mean"] is not None
        ]
        if not rows:
            continue
        fig, ax = plt.subplots(figsize=(8, 4))
        names = [r["agent"] for r in rows]
        m = np.array([r["metrics"]["rms_e_settled"]["mean"] for r in rows])
        lo = np.array([r["metrics"]["rms_e_settled"]["ci95"][0] for r in rows])
        hi = np.array([r["metrics"]["rms_e_settled"]["ci95"][1] for r in rows])
        colors = ["tab:orange" if r["kind"] == "gain" else "tab:blue" for r in rows]
        ax.bar(names, m, yerr=[m - lo, hi - m], capsize=3, color=colors)
        for i, r in enumerate(rows):
            hf = r["metrics"]["hf_power_fraction"]
            div = r["metrics"]["diverged_fraction"]
            note = f"HF {hf:.1%}" + (f"\ndiv {div:.0%}" if div else "")
            ax.annotate(note, (i, hi[i]), ha="center", va="bottom", fontsize=6)
        ax.set_ylabel("settled RMS e [rad]")
        ax.set_title(f"{sc}: settled RMS e per agent (95 % CI)")
        ax.tick_params(axis="x", rotation=30, labelsize=7)
        ax.grid(alpha=0.3, axis="y")
        paths[f"bars_{sc}"] = _save(fig, _named(out, "bars", sc))
    # 4. gain agents: RMS against ||WuT||
    rows = [
        r
        for r in res.results
        if "sweep" not in r
        and r["robust"].get("wu_t") is not None
        and r["metrics"]["rms_e_settled"]["mean"]
    ]
    if rows:
        fig, ax = plt.subplots(figsize=(7, 4))
        for sc in dict.fromkeys(r["scenario"] for r in rows):
            pts = [r for r in rows if r["scenario"] == sc]
            ax.scatter(
                [r["robust"]["wu_t"] for r in pts],
                [r["metrics"]["rms_e_settled"]["mean"] for r in pts],
                s=18,
                label=sc,
            )
            for r in pts:
                ax.annotate(
                    r["agent"],
                    (r["robust"]["wu_t"], r["metrics"]["rms_e_settled"]["mean"]),
                    fontsize=6,
                )
        ax.axvline(1.0, color="r", lw=0.8, ls="--")
        ax.text(1.0, ax.get_ylim()[1], " (24b) ‖WuT‖∞ < 1", color="r", fontsize=7, va="top")
        ax.set_xlabel("‖WuT‖∞ of the observer gain (mean over episodes for gain agents)")
        ax.set_ylabel("settled RMS e [rad]")
        ax.set_yscale("log")
        ax.set_title("robustness guarantee beside performance")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        paths["rms_vs_wut"] = _save(fig, out / "rms_vs_wut.png")
    paths.update(_family_figures(res, out))
    prof = write_profile_figure(res, out / "performance_profiles.png")
    if prof is not None:
        paths["performance_profiles"] = prof
    return paths


def _family_figures(res, out: Path) -> dict[str, Path]:
    """A representative episode per family (its first draw) and the agents x families map."""
    plt = _plt()
    paths: dict[str, Path] = {}
    for fam, traces in res.family_traces.items():
        fig, ax = plt.subplots(figsize=(8, 3.2))
        for name, (t, e) in traces.items():
            ax.plot(t, e, lw=0.7, label=name)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("e [rad]")
        ax.set_title(f"family {fam}: tracking error of its first episode")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        paths[f"family_{fam}"] = _save(fig, _named(out, "family", fam))
    summ = family_summary(res)
    fams = [f.name for f in res.config.families]
    agents = [
        a for a, row in summ.items() if any(row["families"].get(f, {}).get("ratio") for f in fams)
    ]
    if agents and fams:
        M = np.array(
            [
                [
                    np.nan
                    if summ[a]["families"].get(f, {}).get("ratio") is None
                    else summ[a]["families"][f]["ratio"]
                    for f in fams
                ]
                for a in agents
            ]
        )
        fig, ax = plt.subplots(figsize=(1.2 * len(fams) + 3, 0.45 * len(agents) + 1.5))
        im = ax.imshow(np.log2(M), cmap="RdYlGn_r", vmin=-2, vmax=2, aspect="auto")
        ax.set_xticks(range(len(fams)), fams, rotation=30, fontsize=8)
        ax.set_yticks(range(len(agents)), agents, fontsize=8)
        for i in range(len(agents)):
            for j in range(len(fams)):
                if np.isfinite(M[i, j]):
                    ax.text(j, i, f"{M[i, j]:.2f}", ha="center", va="center", fontsize=7)
        fig.colorbar(im, ax=ax, label=f"log2 ratio to {res.config.family_base}")
        ax.set_title(f"settled RMS e / {res.config.family_base}'s, per family")
        paths["families_heatmap"] = _save(fig, out / "families_heatmap.png")
    return paths
