"""The files and JSON of ``dob synth``: a design's metrics, Fig. 5 and Fig. 6, the design file.

:func:`result_json` and :func:`all_json` are what ``--json`` prints (non-finite numbers as
``null``), :func:`plot_result` and :func:`plot_methods` the figures, :func:`save_result`
the design file. Errors name the argument: ``plot`` or ``save`` (the command line maps
them to its flags).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dob_env.analysis.freqresp import system_response
from dob_env.designs import save_design
from dob_env.errors import ConfigError
from dob_env.plain import finite_or_none
from dob_env.synthesis.problem import loop_model
from dob_env.synthesis.result import SynthesisResult
from train.io.figures import save_figure

__all__ = [
    "all_json",
    "finite_or_none",
    "plot_methods",
    "plot_result",
    "result_json",
    "save_result",
]


def result_json(res: SynthesisResult) -> dict:
    """The JSON object ``dob synth --json`` prints (non-finite numbers become ``null``)."""
    out = res.as_dict()
    out["metrics"] = {k: finite_or_none(v) for k, v in out["metrics"].items()}
    return out


def all_json(results, skipped: dict[str, str], rows, paper) -> dict:
    """The JSON object ``dob synth --method all --json`` prints."""
    clean_rows = [
        {
            **r,
            "ours": {k: finite_or_none(v) for k, v in r["ours"].items()},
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


def plot_result(res: SynthesisResult, path: Path) -> list[Path]:
    """Write Fig. 5 (objective history) to ``path`` and Fig. 6 (Bode) beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    save_figure(fig, path, dpi=120, field="plot")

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
    save_figure(fig, bode, dpi=120, field="plot")
    return [path, bode]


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
    save_figure(fig, path, dpi=120, field="plot")
    return [path]


def save_result(
    path, problem, res: SynthesisResult, source: str, *, overwrite: bool = False
) -> None:
    """Write the design ``res`` of ``problem`` to ``path``, with the command ``source``."""
    try:
        save_design(
            path,
            res.L,
            overwrite=overwrite,
            source=source,
            problem=problem.as_dict(),
            metrics={k: finite_or_none(v) for k, v in res.metrics.as_dict().items()},
            notes=str(res.message),
        )
    except OSError as exc:
        raise ConfigError("save", f"cannot write {path}: {exc.strerror}") from exc
    except ConfigError as exc:
        raise ConfigError("save", exc.message) from exc
