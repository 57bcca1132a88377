"""Gain schedules over the reference frequency: an internal model that knows the reference.

A controller knows its reference, hence its frequency. Adding a mode at that frequency to
the DOB's internal model (Remark 1 (iii) of the paper: "a wide variety of exogenous
disturbances can be transparently accommodated into this design by incorporating their
signal models in A_w") cancels what the paper's model cannot: the actuator-slope mismatch
:math:`(K_N/\\bar K_N - 1) v`, whose largest part oscillates with the reference.

The reference frequency changes from episode to episode, so one gain is not enough. A
:class:`ReferenceSchedule` holds gains synthesized offline (:func:`synthesize_schedule`)
on a grid of reference frequencies, each for the problem's internal model with its *last*
mode moved to that frequency, and each feasible for (24b)-(24d) (and the sampled (24b) when
the problem asks for it). Between grid points it interpolates the observer polynomial in
the pole coordinates of :class:`dob_env.synthesis.toolkit.PoleParametrization` (so (24d)
and the pole bound hold by construction) and maps it to the gain of the episode's own
internal model (:class:`dob_env.analysis.freqresp.ObserverPolynomialMap`);
:func:`verify_schedule` checks every constraint on a dense grid.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from dob_env.analysis.freqresp import ObserverPolynomialMap
from dob_env.config import from_dict, read_yaml, to_dict
from dob_env.designs import SCHEDULE_KIND, is_schedule, resolve_controller
from dob_env.errors import ConfigError, NonFiniteError, check_finite
from dob_env.files import write_text_atomic
from dob_env.model.discrete import READOUTS, DiscreteObserver, discrete_observer
from dob_env.model.disturbance import ExoSystem, ResonantMode
from dob_env.model.observer import AugmentedSystem, nominal_augmented, nominal_key
from dob_env.resources import resolve_config
from dob_env.synthesis.problem import SynthesisProblem, evaluate_gain, sampled_loop
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisWarning
from dob_env.synthesis.schedule_table import ChebyshevTable
from dob_env.synthesis.toolkit import PoleParametrization
from dob_env.units import TWO_PI

__all__ = [
    "ReferenceSchedule",
    "load_schedule",
    "save_schedule",
    "synthesize_schedule",
    "verify_schedule",
    "with_reference_mode",
]

log = logging.getLogger(__name__)

_KEYS = frozenset(
    {
        "kind",
        "realization",
        "problem",
        "freqs_hz",
        "coords",
        "metrics",
        "fallback",
        "source",
        "notes",
    }
)


def with_reference_mode(exo: ExoSystem, freq_hz: float) -> ExoSystem:
    """``exo`` with its last mode moved to ``freq_hz`` (its damping and amplitude kept)."""
    if not exo.modes:
        raise ConfigError("exo.modes", "a reference schedule needs a mode to move (the last one)")
    f = float(check_finite("freq_hz", freq_hz))
    if f <= 0:
        raise ConfigError("freq_hz", f"the reference frequency must be > 0, got {f}")
    last = exo.modes[-1]
    return exo.with_last_mode(
        ResonantMode(omega=TWO_PI * f, zeta=last.zeta, amplitude=last.amplitude)
    )


def _param(problem: SynthesisProblem, n: int) -> PoleParametrization:
    m = problem.solver.pole_margin
    return PoleParametrization(n, problem.sigma_s * (1.0 + m), problem.radius * (1.0 - m))


#: Tables of the schedules' gains and observers, by content (:meth:`ReferenceSchedule._table`).
_SHARED_TABLES: dict = {}
#: Tables kept at most (a few kB each; cleared when full).
_MAX_SHARED_TABLES = 64

#: Relative slack of the coordinate bounds (a design on a bound, rounded in the file).
_BOUND_SLACK = 1e-6


def _check_coordinates(x: np.ndarray, bounds: list[tuple[float, float]]) -> None:
    """Every pole coordinate inside the box of :meth:`PoleParametrization.bounds`.

    A coordinate outside it is no design of the problem: its poles lie right of
    :math:`-\\sigma_s` or beyond the pole bound, and a huge one overflows the polynomial.
    """
    lo, hi = np.array(bounds, dtype=float).T
    slack = _BOUND_SLACK * np.maximum(1.0, np.abs(hi))
    bad = np.argwhere((x < lo - slack) | (x > hi + slack))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise ConfigError(
            f"schedule.coords[{i}][{j}]",
            f"{x[i, j]:.6g} lies outside [{lo[j]:g}, {hi[j]:.6g}], the pole coordinates of "
            "the problem's decay rate sigma_s and pole bound",
        )


def _check_fallback(name: str, problem: SynthesisProblem, exo: ExoSystem) -> None:
    """The fallback design exists and has the length of the internal model it serves."""
    if is_schedule(name):
        raise ConfigError("schedule.fallback", f"{name!r} is a gain schedule, not one design")
    try:
        resolve_controller(name, AugmentedSystem(problem.plant, exo))
    except ConfigError as exc:
        why = exc.message if exc.field == "controller" else str(exc)
        raise ConfigError("schedule.fallback", f"{name!r}: {why}") from exc


@dataclass(frozen=True, eq=False)
class ReferenceSchedule:
    """Observer gains over the reference frequency (see the module docstring).

    Parameters
    ----------
    problem : SynthesisProblem
        The problem each grid point solved, its internal model's last mode being the
        reference mode (its frequency in the file is a placeholder).
    freqs_hz : tuple of float
        Grid of reference frequencies [Hz], increasing.
    coords : tuple of tuple of float
        Pole coordinates (:class:`PoleParametrization`) of the design at each grid point.
    metrics : tuple of dict
        Exact Table 1 quantities of each grid design (informative).
    fallback : str or None
        The design (a name in ``configs/designs/``) for references without a line in the
        band, with the internal model without its reference mode (:meth:`fallback_exo`).
    tabulated : bool
        Whether :meth:`gain` and :meth:`observer` read tables built once per nominal model
        (:meth:`gain_table`, :meth:`observer_table`; the default, and what the envs, the
        simulator, the bench and :func:`verify_schedule` use) or recompute each frequency
        exactly (``False``: the reference the tables are built from and tested against).
    """

    problem: SynthesisProblem
    freqs_hz: tuple[float, ...]
    coords: tuple[tuple[float, ...], ...]
    metrics: tuple[dict, ...] = ()
    fallback: str | None = None
    tabulated: bool = True
    _cache: dict = field(init=False, repr=False, default_factory=dict)
    _tables: dict = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        f = check_finite("schedule.freqs_hz", self.freqs_hz).ravel()
        if f.size < 1 or np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise ConfigError("schedule.freqs_hz", "expected increasing frequencies > 0")
        top = self.problem.solver.wide_range_rad_s[1] / TWO_PI  # the grid the solver checks
        if self.problem.sampled is not None:
            top = min(top, 0.5 / self.problem.sampled.dt)  # Nyquist of the sampled loop
        if f[-1] >= top:
            raise ConfigError(
                f"schedule.freqs_hz[{f.size - 1}]",
                f"{f[-1]:.6g} Hz is not below {top:.6g} Hz (the problem's frequency range)",
            )
        x = check_finite("schedule.coords", self.coords)
        n = 2 + self.problem.exo.n
        if x.shape != (f.size, n):
            raise ConfigError(
                "schedule.coords", f"expected {f.size} rows of {n} coordinates, got {x.shape}"
            )
        _check_coordinates(x, _param(self.problem, n).bounds())
        if self.fallback is not None:
            _check_fallback(self.fallback, self.problem, self.fallback_exo())
        object.__setattr__(self, "freqs_hz", tuple(float(v) for v in f))
        object.__setattr__(self, "coords", tuple(tuple(float(v) for v in row) for row in x))

    @property
    def range_hz(self) -> tuple[float, float]:
        """The scheduled band of reference frequencies."""
        return self.freqs_hz[0], self.freqs_hz[-1]

    def exo_for(self, freq_hz: float) -> ExoSystem:
        """The internal model at reference frequency ``freq_hz`` (one object per frequency)."""
        key = ("exo", float(freq_hz))
        exo = self._cache.get(key)
        if exo is None:
            exo = with_reference_mode(self.problem.exo, freq_hz)
            self._remember(key, exo)
        return exo

    def _remember(self, key, value) -> None:
        if len(self._cache) > 4096:
            self._cache.clear()
        self._cache[key] = value

    def fallback_exo(self) -> ExoSystem:
        """The internal model without its reference mode (for :attr:`fallback`)."""
        return dataclasses.replace(self.problem.exo, modes=self.problem.exo.modes[:-1])

    def reference_line(self, reference, plant=None) -> float | None:
        """The reference line [Hz] the internal model gets, or ``None`` (use the fallback).

        Of the reference's lines (:meth:`dob_env.model.signals.ReferenceConfig.lines`)
        inside the scheduled band, the one whose inverse-model torque
        :math:`A |k - J\\omega^2|` is largest: the actuator-slope mismatch is proportional
        to the torque, so that line carries most of the disturbance it causes.
        """
        p = self.problem.plant if plant is None else plant
        lo, hi = self.range_hz
        best, best_torque = None, -1.0
        for f, a in reference.lines():
            if not lo * (1 - 1e-12) <= f <= hi * (1 + 1e-12):
                continue
            torque = a * abs(p.k - p.J * (TWO_PI * f) ** 2)
            if torque > best_torque:
                best, best_torque = f, torque
        return best

    def problem_for(self, freq_hz: float) -> SynthesisProblem:
        """The synthesis problem at reference frequency ``freq_hz``."""
        return dataclasses.replace(self.problem, exo=self.exo_for(freq_hz))

    def coordinates(self, freq_hz: float) -> np.ndarray:
        """Pole coordinates at ``freq_hz``: linear interpolation between grid points.

        Raises
        ------
        ConfigError
            If ``freq_hz`` lies outside the scheduled band (no gain was proven there).
        """
        f = float(check_finite("freq_hz", freq_hz))
        lo, hi = self.range_hz
        if not lo * (1 - 1e-12) <= f <= hi * (1 + 1e-12):
            raise ConfigError(
                "reference.freq_hz",
                f"{f:g} Hz lies outside the gain schedule's band [{lo:g}, {hi:g}] Hz",
            )
        x = np.asarray(self.coords)
        return np.array([np.interp(f, self.freqs_hz, x[:, j]) for j in range(x.shape[1])])

    def gain(self, freq_hz: float, plant=None) -> np.ndarray:
        """The observer gain ``L`` (``tf2ss``) for reference frequency ``freq_hz``.

        ``plant`` (default the problem's) gives the nominal model of the realization. With
        :attr:`tabulated` (the default) read from :meth:`gain_table` (within its error
        estimate of :meth:`exact_gain`, and equal to it on the schedule's grid).

        Raises
        ------
        ConfigError
            If ``freq_hz`` lies outside the scheduled band.
        """
        if not self.tabulated or len(self.freqs_hz) < 2:
            return self.exact_gain(freq_hz, plant)
        f = self._in_band(freq_hz)
        p = self.problem.plant if plant is None else plant
        L = self.gain_table(p)(f, self._exact_gain_of(p))
        L.setflags(write=False)
        return L

    def exact_gain(self, freq_hz: float, plant=None) -> np.ndarray:
        """:meth:`gain` computed at ``freq_hz`` itself, with no table (read-only, memoized).

        The internal model at ``freq_hz``, its augmented system and the exact map from the
        interpolated observer polynomial to the gain
        (:class:`~dob_env.analysis.freqresp.ObserverPolynomialMap`).
        """
        key = (float(freq_hz), None if plant is None else plant)
        L = self._cache.get(key)
        if L is None:
            p = self.problem.plant if plant is None else plant
            aug = nominal_augmented(*nominal_key(p, self.exo_for(freq_hz)))
            param = _param(self.problem, aug.n)
            L = ObserverPolynomialMap(aug).gain(param.coefficients(self.coordinates(freq_hz)))
            L.setflags(write=False)
            self._remember(key, L)
        return L

    def _in_band(self, freq_hz: float) -> float:
        """``freq_hz`` clipped into the band (:meth:`coordinates`' tolerance), or raise."""
        f = float(check_finite("freq_hz", freq_hz))
        lo, hi = self.range_hz
        if not lo * (1 - 1e-12) <= f <= hi * (1 + 1e-12):
            raise ConfigError(
                "reference.freq_hz",
                f"{f:g} Hz lies outside the gain schedule's band [{lo:g}, {hi:g}] Hz",
            )
        return min(max(f, lo), hi)

    def gain_table(self, plant=None) -> ChebyshevTable:
        """The table of :meth:`exact_gain` over the band for one nominal model.

        Breaks at the schedule's grid (the pole coordinates have kinks there), Chebyshev
        points in between (:class:`~dob_env.synthesis.schedule_table.ChebyshevTable`); a
        segment is built when :meth:`gain` first asks for a frequency in it.
        """
        p = self.problem.plant if plant is None else plant
        return self._table(("gain", nominal_key(p, self.problem.exo)[:5]))

    def _exact_gain_of(self, plant):
        """``f -> exact_gain(f, plant)``: what :meth:`gain_table` tabulates."""
        return lambda f: self.exact_gain(f, plant)

    def _table(self, key: tuple) -> ChebyshevTable:
        """The table ``key`` of this schedule, shared by every schedule of the same content.

        An env, an evaluation or a bench row each load the schedule anew; the tables depend
        only on the problem, the grid and the coordinates, so the process builds each
        segment once (:data:`_SHARED_TABLES`).
        """
        table = self._tables.get(key)
        if table is None:
            content = self._cache.get("content")
            if content is None:
                problem = yaml.safe_dump(to_dict(self.problem), sort_keys=True)
                content = self._cache["content"] = (problem, self.freqs_hz, self.coords)
            shared = (content, key)
            table = _SHARED_TABLES.get(shared)
            if table is None:
                table = ChebyshevTable(np.asarray(self.freqs_hz))
                if len(_SHARED_TABLES) >= _MAX_SHARED_TABLES:
                    _SHARED_TABLES.clear()
                _SHARED_TABLES[shared] = table
            self._tables[key] = table
        return table

    def observer_table(
        self, plant=None, *, dt: float, hold: str = "zoh", lookahead: float = 0.0
    ) -> ChebyshevTable:
        """The table of the discrete observer (:func:`dob_env.model.discrete.discrete_observer`).

        Of the exact gain at each node, with its internal model, for one nominal model and
        one sample time, hold and lookahead; its vector is ``[Od, readouts, feedthrough,
        gamma1]`` flattened (:meth:`observer` unpacks it).
        """
        p = self.problem.plant if plant is None else plant
        key = nominal_key(p, self.problem.exo)[:5]
        return self._table(("observer", key, float(dt), hold, float(lookahead)))

    def _exact_observer_of(self, plant, dt: float, hold: str, lookahead: float):
        """``f -> [Od, readouts, feedthrough, gamma1]`` of the exact path at ``f``."""

        def exact(f: float) -> np.ndarray:
            aug = nominal_augmented(*nominal_key(plant, self.exo_for(f)))
            L = self.exact_gain(f, plant)
            ob = discrete_observer(aug, L, dt, hold=hold, lookahead=lookahead)
            return np.concatenate([ob.Od.ravel(), ob.readouts.ravel(), ob.feedthrough, ob.gamma1])

        return exact

    def observer(
        self, freq_hz: float, plant=None, *, dt: float, hold: str = "zoh", lookahead: float = 0.0
    ) -> DiscreteObserver:
        """The discrete observer of :meth:`gain` at ``freq_hz``, from :meth:`observer_table`.

        Without :attr:`tabulated`, the exact discretization of :meth:`exact_gain`.
        """
        f = self._in_band(freq_hz)
        p = self.problem.plant if plant is None else plant
        if not self.tabulated or len(self.freqs_hz) < 2:
            aug = nominal_augmented(*nominal_key(p, self.exo_for(f)))
            return discrete_observer(aug, self.exact_gain(f, p), dt, hold=hold, lookahead=lookahead)
        table = self.observer_table(p, dt=dt, hold=hold, lookahead=lookahead)
        v = table(f, self._exact_observer_of(p, dt, hold, lookahead))
        n = 2 + self.problem.exo.n
        m = len(READOUTS)
        i = n * (n + 2)
        j = i + m * n
        od, R, ft, g1 = v[:i].reshape(n, n + 2), v[i:j].reshape(m, n), v[j : j + m], v[j + m :]
        for a in (od, R, ft, g1):
            a.setflags(write=False)
        return DiscreteObserver(od, R, ft, g1, hold, float(lookahead))

    def as_dict(self, source: str = "") -> dict:
        """The YAML-ready content of a schedule file."""
        out = {
            "kind": SCHEDULE_KIND,
            "realization": "tf2ss",
            "problem": to_dict(self.problem),
            "freqs_hz": list(self.freqs_hz),
            "coords": [list(row) for row in self.coords],
            "metrics": [dict(m) for m in self.metrics],
        }
        if self.fallback is not None:
            out["fallback"] = self.fallback
        if source:
            out["source"] = source
        return out


def load_schedule(name_or_path: str | Path) -> ReferenceSchedule:
    """Load a schedule file (a name in ``configs/designs/`` or a path)."""
    path = resolve_config("designs", name_or_path, field="schedule")
    data = read_yaml(path, "schedule")
    unknown = set(data) - _KEYS
    if unknown:
        raise ConfigError(
            f"schedule.{sorted(unknown)[0]}", f"unknown key; allowed keys are {sorted(_KEYS)}"
        )
    if data.get("kind") != SCHEDULE_KIND:
        raise ConfigError("schedule.kind", f"must be {SCHEDULE_KIND!r}, got {data.get('kind')!r}")
    if data.get("realization") != "tf2ss":
        raise ConfigError("schedule.realization", "must be 'tf2ss'")
    for key in ("problem", "freqs_hz", "coords"):
        if key not in data:
            raise ConfigError(f"schedule.{key}", f"missing in {path}")
    problem = from_dict(SynthesisProblem, data["problem"], "schedule.problem")
    metrics = data.get("metrics") or []
    if not isinstance(metrics, list):
        raise ConfigError("schedule.metrics", "expected a list")
    fallback = data.get("fallback")
    if fallback is not None and not isinstance(fallback, str):
        raise ConfigError("schedule.fallback", f"expected a design name, got {fallback!r}")
    return ReferenceSchedule(
        problem,
        tuple(data["freqs_hz"]),
        tuple(map(tuple, data["coords"])),
        tuple(metrics),
        fallback,
    )


def save_schedule(
    path: str | Path,
    schedule: ReferenceSchedule,
    source: str = "",
    *,
    overwrite: bool = True,
    field: str = "schedule",
) -> Path:
    """Write ``schedule`` to ``path`` (YAML), atomically (``overwrite=False``: never over a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(schedule.as_dict(source), sort_keys=False)
    return write_text_atomic(path, text, field=field, exclusive=not overwrite)


def _point_metrics(problem: SynthesisProblem, L) -> dict:
    m = evaluate_gain(problem, L)
    out = {k: float(v) if isinstance(v, float) else v for k, v in m.as_dict().items()}
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()
    }


def synthesize_schedule(
    problem: SynthesisProblem,
    freqs_hz: Sequence[float],
    *,
    progress: bool = False,
    warm_start: ReferenceSchedule | None = None,
) -> ReferenceSchedule:
    """Synthesize one gain per reference frequency (``nlp``), warm-started along the grid.

    Each point solves ``problem`` with the last internal-model mode at that frequency;
    the solution of the previous point (its observer poles placed on the new model) is an
    extra start of the next, so that neighbouring designs stay close and the interpolation
    between them stays feasible (:func:`verify_schedule` checks it).

    With ``warm_start`` (a schedule of the same internal model, pole coordinates and band,
    e.g. for a tightened problem): a point where its gain already satisfies every
    constraint of ``problem`` keeps that gain unchanged (its pole coordinates copied);
    the others are re-synthesized from its gain alone (``nlp`` with ``from_x0_only``), and
    only if that fails by the usual multi-start.

    Raises
    ------
    ConfigError
        If a grid point has no feasible design (naming the frequency and the constraint),
        or ``warm_start`` does not cover the grid or has other pole coordinates.
    """
    freqs = sorted(float(f) for f in check_finite("freqs_hz", freqs_hz).ravel())
    if warm_start is not None:
        _check_warm_start(problem, freqs, warm_start)
    coords, metrics = [], []
    prev_poles = None
    bar = tqdm(freqs, desc="dob synth (schedule)", unit="point", disable=not progress)
    for f in bar:
        prob = dataclasses.replace(problem, exo=with_reference_mode(problem.exo, f))
        aug = AugmentedSystem(prob.plant, prob.exo)
        param = _param(prob, aug.n)
        how = "synthesized"
        res = None
        if warm_start is not None:
            Lw = warm_start.gain(f)
            if evaluate_gain(prob, Lw).feasible:
                how = "kept"
                x, L = warm_start.coordinates(f), Lw
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", SynthesisWarning)
                    try:
                        res = synthesize(prob, "nlp", x0=Lw, from_x0_only=True)
                    except NonFiniteError:
                        res = None
                how = "repaired"
        if how != "kept":
            if res is None or not res.feasible:
                x0 = None if prev_poles is None else aug.place(prev_poles)
                try:
                    res = synthesize(prob, "nlp", x0=x0)
                except NonFiniteError:
                    res = None
                if (res is None or not res.feasible) and x0 is not None:
                    res = synthesize(prob, "nlp")  # the warm start led nowhere: cold starts
                how = "synthesized"
            if not res.feasible:
                raise ConfigError("schedule", f"no feasible design at {f:g} Hz: {res.message}")
            L = res.L
            x = param.from_poles(aug.eigenvalues(L))
        coords.append(x)
        point = {"freq_hz": f, **_point_metrics(prob, L)}
        if warm_start is not None:
            point["design"] = how
        metrics.append(point)
        prev_poles = _distinct_poles(aug.eigenvalues(L))
        bar.set_postfix(f=f"{f:g}", obj=f"{point['band_objective']:.3g}", design=how)
        if not progress:
            log.info("schedule point %g Hz (%s): objective %.4g", f, how, point["band_objective"])
    return ReferenceSchedule(problem, tuple(freqs), tuple(map(tuple, coords)), tuple(metrics))


def _check_warm_start(
    problem: SynthesisProblem, freqs: Sequence[float], warm: ReferenceSchedule
) -> None:
    """``warm`` can seed ``problem``'s schedule: same internal model size and pole box."""
    n = 2 + problem.exo.n
    if 2 + warm.problem.exo.n != n:
        raise ConfigError(
            "warm_start", f"its internal model has order {warm.problem.exo.n}, not {n - 2}"
        )
    if _param(warm.problem, n) != _param(problem, n):
        raise ConfigError(
            "warm_start",
            "its pole coordinates differ (sigma_s, max_pole_magnitude or solver.pole_margin)",
        )
    lo, hi = warm.range_hz
    out = [f for f in freqs if not lo * (1 - 1e-12) <= f <= hi * (1 + 1e-12)]
    if out:
        raise ConfigError("warm_start", f"{out[0]:g} Hz lies outside its band [{lo:g}, {hi:g}] Hz")


def _distinct_poles(poles: np.ndarray) -> np.ndarray:
    """``poles`` nudged apart where two coincide (pole placement needs distinct poles)."""
    out = np.array(poles, dtype=complex)
    for i in range(out.size):
        for j in range(i):
            if abs(out[i] - out[j]) < 1e-6 * max(1.0, abs(out[i])):
                out[i] = out[i] * (1 + 1e-5) if out[i].imag == 0 else out[i]
    return out


def verify_schedule(
    schedule: ReferenceSchedule, freqs_hz: Sequence[float], *, delays: Sequence[int] = (0,)
) -> list[dict]:
    """Every constraint of every scheduled gain at the frequencies ``freqs_hz`` (a dense grid).

    Returns one row per frequency: the exact (24b), (24c), (24d), the pole bound, the
    sampled (24b) (``wu_t_sampled``, on the problem's sampled loop), ``feasible`` (all of
    them), and, for each delay in ``delays``, the stable range of :math:`K_N` of the
    sampled loop as it runs (gravity and the sampled feedback linearization included).

    The gains checked are those :meth:`ReferenceSchedule.gain` gives, the loops' own: with
    :attr:`~ReferenceSchedule.tabulated` the table's, so the guarantees hold for what the
    table gives. Each row then also has ``table_error``, the largest difference of the
    table's gain from :meth:`~ReferenceSchedule.exact_gain` relative to each entry's
    largest magnitude on the table's segment (``None`` without a table).
    """
    rows = []
    tabulated = schedule.tabulated and len(schedule.freqs_hz) >= 2
    for f in freqs_hz:
        prob = schedule.problem_for(f)
        L = schedule.gain(f)
        table_error = None
        if tabulated:
            p = schedule.problem.plant
            scale = schedule.gain_table().scale_at(f, schedule._exact_gain_of(p))
            table_error = float(np.max(np.abs(L - schedule.exact_gain(f)) / scale))
        m = evaluate_gain(prob, L, dt=(prob.sampled.dt if prob.sampled else 1e-3))
        r = prob.max_pole_magnitude
        feasible = bool(
            m.feasible and m.wu_t_sampled < 1.0 and (r is None or m.max_abs_eig <= r * (1 + 1e-9))
        )
        row = {"freq_hz": float(f), **m.as_dict(), "feasible": feasible}
        row["table_error"] = table_error
        loop = sampled_loop(prob, L)
        spec = prob.sampled
        for d in delays:
            lo, hi = dataclasses.replace(loop, delay_steps=int(d), gravity=True).stable_slopes(
                high=4.0 * prob.plant.K_N_nominal
            )
            row[f"stable_K_N_delay{d}"] = [lo, hi]
        del spec
        rows.append(row)
    return rows
