"""The learning curve of a ``dob train`` run: ``learning_curve.png`` in its run folder.

Two panels over the training steps: the mean return and length of the training episodes
that ended in each rollout (SB3's ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``,
from ``VecMonitor``), and the held-out settled RMS error of each evaluation
(``evaluations.csv``), the score the best model is kept by.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from dob_env.files import atomic_path

__all__ = ["LEARNING_CURVE", "write_learning_curve"]

#: File name of the figure in the run folder.
LEARNING_CURVE = "learning_curve.png"


def write_learning_curve(
    out: str | Path, rollouts: Sequence[dict], evaluations: Sequence[dict], *, title: str = ""
) -> Path:
    """Draw the curve into ``out / learning_curve.png`` (atomically) and return its path.

    Parameters
    ----------
    out : str or Path
        The run folder.
    rollouts : sequence of dict
        ``{"step", "ep_rew_mean", "ep_len_mean"}`` after each rollout.
    evaluations : sequence of dict
        Rows of ``evaluations.csv`` (``step``, ``rms_e_settled``).
    title : str
        Figure title (the agent, algorithm and seed).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(out) / LEARNING_CURVE
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    try:
        if rollouts:
            steps = [r["step"] for r in rollouts]
            top.plot(steps, [r["ep_rew_mean"] for r in rollouts], lw=1.0, label="ep_rew_mean")
            top.set_ylabel("training episode return")
            twin = top.twinx()
            twin.plot(steps, [r["ep_len_mean"] for r in rollouts], lw=0.8, color="grey")
            twin.set_ylabel("episode length (grey)")
        else:
            top.text(0.5, 0.5, "no training episode ended", ha="center", transform=top.transAxes)
        good = [r for r in evaluations if r.get("rms_e_settled") is not None]
        if good:
            bottom.semilogy(
                [r["step"] for r in good], [r["rms_e_settled"] for r in good], "o-", ms=3
            )
        bottom.set_ylabel("held-out settled RMS e [rad]")
        bottom.set_xlabel("environment steps")
        if title:
            top.set_title(title)
        fig.tight_layout()
        with atomic_path(path, field="out") as tmp:
            fig.savefig(tmp, dpi=100)
    finally:
        plt.close(fig)
    return path
