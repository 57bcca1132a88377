"""The outputs of ``dob certify``: the aligned table, ``report.md``, ``certificate.json`` and the PNG."""

from __future__ import annotations

import json
from pathlib import Path

from dob_env.files import atomic_path, write_text_atomic
from train.certify.run import DISK_MARGIN_RATIO_BAR
from train.evaluation.formatting import format_against, format_range

__all__ = [
    "format_table",
    "report_markdown",
    "write_certificate",
]


def _f(x, fmt: str = ".3f", none: str = "n/a") -> str:
    return none if x is None else format(x, fmt)


def _delay(k: int) -> str:
    return "unstable" if k < 0 else str(k)


def _rows(cert: dict) -> list[tuple[str, str, list[str]]]:
    """``(label, base, [per seed])`` of the table."""
    b = cert["base"]
    seeds = cert["seeds"]
    rows = []

    def add(label, base, fn):
        rows.append((label, base, [fn(s) for s in seeds]))

    def dm(m):
        return (
            f"{_f(m['disk_margin'])} ({_f(m['disk_gain_margin_db'], '.1f')} dB, "
            f"{_f(m['disk_phase_margin_deg'], '.0f')}°) / {_f(m['disk_margin_kn_set'])}"
        )

    def states(key):
        return lambda s: "{} / {} / {}".format(
            *(_f(s["operating_points"][key][k]) for k in ("median", "p5", "worst"))
        )

    add(
        "disk margin α at K̄N (gain, phase) / worst K_N, median J",
        dm(b),
        lambda s: dm(s["at_median_jacobian"]),
    )
    add("disk margin α at K̄N, states: median / 5 % / worst", "–", states("disk_margin"))
    add("disk margin α worst K_N, states: median / 5 % / worst", "–", states("disk_margin_kn_set"))
    add(
        "delay margin [samples] at K̄N / worst K_N, median J",
        f"{_delay(b['delay_margin_samples'])} / {_delay(b['delay_margin_kn_set'])}",
        lambda s: (
            f"{_delay(s['at_median_jacobian']['delay_margin_samples'])} / "
            f"{_delay(s['at_median_jacobian']['delay_margin_kn_set'])}"
        ),
    )
    add(
        "delay margin [samples] at K̄N / worst K_N, worst state",
        "–",
        lambda s: (
            f"{_delay(s['operating_points']['delay_margin_samples']['worst'])} / "
            f"{_delay(s['operating_points']['delay_margin_samples']['worst_kn_set'])}"
        ),
    )
    add(
        "stable K_N range, median J",
        format_range(b["stable_kn"], cert["settings"].get("kn_set")),
        lambda s: format_range(
            s["at_median_jacobian"]["stable_kn"], cert["settings"].get("kn_set")
        ),
    )
    add(
        "states whose range holds the K_N set",
        "100 %" if b["kn_set_inside"] else "0 %",
        lambda s: f"{100 * s['operating_points']['kn_set_inside_fraction']:.0f} %",
    )
    add(
        "‖W_u T‖∞ (24b) at the plant input, median J",
        _f(b["wu_t"]),
        lambda s: _f(s["at_median_jacobian"]["wu_t"]),
    )
    add(
        "frozen-unstable states (nominal / own loop / K_N set)",
        "0 %" if (b["spectral_radius"] or 2.0) < 1.0 else "100 %",
        lambda s: "{:.1f} / {:.1f} / {:.1f} %".format(
            *(
                100 * s["frozen"][k]
                for k in (
                    "unstable_fraction",
                    "unstable_fraction_own_loop",
                    "unstable_fraction_kn_set",
                )
            )
        ),
    )

    def lyap(x):
        return f"{x['positive']}/{x['episodes']} ({x['positive_whole_episode']} whole episode)"

    add(
        "episodes with a positive Lyapunov exponent",
        lyap(b["lyapunov"]),
        lambda s: lyap(s["lyapunov"]) + f", max {_f(s['lyapunov']['max'], '+.2f')}/s",
    )
    add(
        "median ∂ρ/∂e [N m/rad]",
        "0",
        lambda s: _f(s["jacobian"]["entries"]["tracking_error"]["median"], ".1f"),
    )

    def lip(key):
        return lambda s: _f(s["lipschitz"].get("bounds", {}).get(key), ".2f", "–")

    add("Lipschitz bound, layer norms [N m/unit] [2]", "0", lip("layer_product"))
    add("Lipschitz bound, LipSDP-Neuron [2]", "0", lip("lipsdp"))
    add(
        "small gain: bound × ‖H‖∞ (< 1 proves) [2]",
        "0",
        lambda s: (
            "{} ({})".format(
                _f(s["lipschitz"]["small_gain"]["loop_gain"], ".1f"),
                "proves" if s["lipschitz"]["small_gain"]["certified"] else "does not certify",
            )
            if s["lipschitz"].get("available")
            else "–"
        ),
    )
    return rows


def format_table(cert: dict) -> str:
    """The short aligned table ``dob certify`` prints (base vs with the policy, per seed)."""
    rows = _rows(cert)
    heads = ["", "base"] + [
        f"seed {s['training_seeds'][0]}" if s["training_seeds"] else s["agent"]
        for s in cert["seeds"]
    ]
    table = [heads] + [[label, base, *vals] for label, base, vals in rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(heads))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in table]
    st = cert["settings"]
    head = (
        f"dob certify: {cert['agent']} ({len(cert['seeds'])} polic{'y' if len(cert['seeds']) == 1 else 'ies'}), "
        f"operating points of {', '.join(st['scenarios'])} ({st['episodes']} episodes, seed {st['seed']}), "
        f"K_N set [{st['kn_set'][0]:g}, {st['kn_set'][1]:g}] ({st['kn_points']} slopes)"
    )
    notes = [
        "J: the policy's Jacobian (its elementwise median over the visited states, or each "
        "sampled state's own); α = 1/‖S_L − I/2‖∞ at the plant input.",
        "[2] proofs (upper bounds; small gain: the linear loop model with the network as it is).",
        "Everything else with the policy is a local, linearized, frozen-time estimate; the base "
        "loop's figures are exact for its linear model.",
    ]
    return "\n".join([head, *lines, *notes])


def report_markdown(cert: dict) -> str:
    """``report.md``: the table, what is proven and what is estimated, and the settings."""
    st = cert["settings"]
    lines = [f"# dob certify: {cert['agent']}", "", "```", format_table(cert), "```", ""]
    lines += ["## What is proven", ""]
    for p in cert["proofs"]:
        lines.append(
            f"- **{p['kind']}** ({'holds' if p['holds'] else 'does not hold'}): {p['claim']}"
        )
    lines += ["", "## Targets of issue 14 (learned agents)", ""]
    for s in cert["seeds"]:
        t = s["targets"]
        lines.append(
            f"- {s['agent']} seed {s['training_seeds']}: disk margin at the median Jacobian "
            f"{format_against(t['disk_margin_ratio'], DISK_MARGIN_RATIO_BAR)}× the base's "
            f"({'ok' if t['disk_margin_ratio_ok'] else f'below {DISK_MARGIN_RATIO_BAR:g}×'}), "
            f"K_N set inside the stable range: {'yes' if t['kn_set_inside'] else 'no'}, "
            f"episodes with a positive exponent: {s['lyapunov']['positive']} "
            f"({'ok' if t['no_positive_exponent'] else 'not ok'})"
        )
    lines += ["", "## Settings", "", f"- linearization: {st['linearization']}"]
    lines += [f"- {k}: {v}" for k, v in st.items() if k not in ("linearization", "kn_grid")]
    lines += [f"- time: {cert['seconds']:.0f} s", "", "![disk margin](disk_margin.png)", ""]
    return "\n".join(lines)


def _plot(cert: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = cert["curves"]
    st = cert["settings"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name in [k for k in c if k not in ("frequency_hz", "kn")]:
        style = {"color": "k", "lw": 2.0} if name == "base" else {"lw": 1.0}
        label = "base" if name == "base" else f"{name} (median Jacobian)"
        f = [x if x is not None else float("nan") for x in c[name]["disk_margin_vs_frequency"]]
        ax1.plot(c["frequency_hz"], f, label=label, **style)
        k = [x if x is not None else float("nan") for x in c[name]["disk_margin_vs_kn"]]
        ax2.plot(c["kn"], k, label=label, **style)
    ax1.set_xlabel("frequency at the control rate [Hz] (1 kHz loop folded)")
    ax1.set_ylabel("disk margin 1/σ̄(S_L − I/2)")
    ax1.set_title("disk margin at the plant input, nominal slope")
    ax1.set_ylim(bottom=0)
    lo, hi = st["kn_set"]
    ax2.axvspan(lo, hi, color="tab:green", alpha=0.12, label="K_N uncertainty set")
    b = cert["base"]["stable_kn"]
    for x in b:
        if x is not None:
            ax2.axvline(x, color="k", ls=":", lw=1)
    for s in cert["seeds"]:
        for x in s["at_median_jacobian"]["stable_kn"]:
            if x is not None:
                ax2.axvline(x, color="tab:red", ls=":", lw=0.8)
    ax2.set_xlabel("actuator slope K_N")
    ax2.set_ylabel("disk margin α (0: unstable)")
    ax2.set_title("disk margin against the slope; dotted: stable range edges")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_certificate(cert: dict, out: Path) -> dict[str, Path]:
    """``certificate.json``, ``report.md`` and ``disk_margin.png`` in ``out``, each atomically."""
    out = Path(out)
    paths = {
        "json": out / "certificate.json",
        "report": out / "report.md",
        "plot": out / "disk_margin.png",
    }
    write_text_atomic(paths["json"], json.dumps(cert, indent=1, allow_nan=False))
    write_text_atomic(paths["report"], report_markdown(cert))
    with atomic_path(paths["plot"]) as tmp:
        _plot(cert, tmp)
    return paths
