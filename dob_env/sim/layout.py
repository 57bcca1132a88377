"""The column layout of the kernel's arrays: one table per array, one named view of each.

Each table is a tuple of names (:data:`PARAMS`, :data:`STATE`, :data:`SIGNALS`,
:data:`WORK`, :data:`EXO_ROWS`); its view (:data:`PAR`, :data:`ST`, :data:`SIG`,
:data:`WK`, :data:`EXO`) is a named tuple whose attribute ``name`` is the position of
``name`` in the table, so a column is always read by its name: ``par[:, PAR.dt]``,
``state.sig[:, SIG.y_meas]``, ``x[ST.theta]``. The views are plain tuples of integers, so
numba code reads them as compile-time constants (the kernel itself, and
:mod:`dob_env.envs.residual_compiled`). :data:`PARAM_INDEX` and the other ``*_INDEX``
dicts are the same positions keyed by a name known only at run time.

The arrays themselves are described in :mod:`dob_env.sim.kernel`.
"""

from __future__ import annotations

import collections

__all__ = [
    "EXO",
    "EXO_ROWS",
    "N_READOUTS",
    "N_STATE",
    "PAR",
    "PARAMS",
    "PARAM_INDEX",
    "SIG",
    "SIGNALS",
    "SIGNAL_INDEX",
    "ST",
    "STATE",
    "STATE_INDEX",
    "WK",
    "WORK",
    "WORK_INDEX",
    "const_rows",
    "feedthrough_row",
    "t_signal_row",
    "t_state_row",
]


def _positions(view_type):
    """The view of a table: the instance of its named tuple whose field ``name`` is the position
    of ``name`` (``collections.namedtuple`` rejects duplicate names: no two columns share one).
    """
    return view_type(*range(len(view_type._fields)))


#: Per-env constants, columns of ``par``. ``ref_rot_*`` is :math:`e^{i\omega_r dt}`,
#: ``dist_rot_*`` is :math:`e^{(-\sigma + i\omega) dt/2}`, ``fl_gain`` is
#: :math:`-mgl/\bar K_N` (``feedback_linearization(pi/2, plant)``). ``ff_*`` are the
#: reference feedforward of :class:`dob_env.model.feedforward.ReferenceFeedforward` in phasor form
#: (:meth:`~dob_env.model.feedforward.ReferenceFeedforward.kernel_coefficients`; all 0 without
#: one), ``residual_limit`` the bound on the total residual :math:`|r_{ff} + r|` (inf: none),
#: ``ff_shift_known`` 1 if the observer's known input includes the feedforward's backlash-
#: inverse shift (the shipped ``two-dof``), 0 if the inverse counts as part of the actuator
#: (:attr:`dob_env.model.feedforward.ReferenceFeedforward.shift_known`). ``exo_table`` is 1
#: for an env whose signals come from the per-sample tables ``EX``/``TD`` (a scenario that
#: is not sine-only, :mod:`dob_env.sim.exogenous`; its phasor amplitudes are then 0), and
#: ``slopes_drift`` 1 if its backlash slopes follow a drifting :math:`K_N`;
#: ``sensor_bias`` the constant measurement offset; ``residual_known`` 1 if the observer's
#: known input includes the residual r (the default: the DOB does not reject the correction),
#: 0 if the correction reaches the plant outside it, so that the DOB rejects it like a
#: disturbance at its internal model's modes and the correction acts through :math:`1-Q`.
#: ``ref_lag_*`` are the controller's estimate :math:`\hat d` of its sensor's latency
#: [samples] and :math:`(\cos \omega_r \hat d\,dt, \sin \omega_r \hat d\,dt)`: the
#: controller compares the measurement with the reference delayed by :math:`\hat d`,
#: :math:`e = y_{ref}(t - \hat d\,dt) - y_{meas}` (the carried phasor rotated back, the
#: table read :math:`\hat d` samples back); 0, 1, 0 (the default) is :math:`y_{ref}(t)`.
#: The true tracking error ``e_true`` is always :math:`y_{ref}(t) - \theta(t)`.
PARAMS = (
    "m",
    "l",
    "b",
    "k",
    "g",
    "K_N",
    "K_N_nominal",
    "r_K",
    "J",
    "mgl",
    "backlash",
    "delta1",
    "delta2",
    "slope_up",
    "slope_down",
    "ref_amplitude",
    "ref_omega",
    "ref_phase",
    "dist_amplitude",
    "dist_omega",
    "dist_decay",
    "dist_phase",
    "noise_std",
    "quantization",
    "delay_steps",
    "theta_limit",
    "dt",
    "ref_rot_re",
    "ref_rot_im",
    "dist_rot_re",
    "dist_rot_im",
    "fl_gain",
    "ff_sin",
    "ff_cos",
    "ff_delta1",
    "ff_delta2",
    "ff_rot_re",
    "ff_rot_im",
    "residual_limit",
    "ff_shift_known",
    "exo_table",
    "slopes_drift",
    "sensor_bias",
    "residual_known",
    "ref_lag_steps",
    "ref_lag_cos",
    "ref_lag_sin",
)
#: The view of :data:`PARAMS`: ``PAR.<name>`` is the column of ``par`` (row of ``C``).
_ParamColumns = collections.namedtuple("_ParamColumns", PARAMS)
PAR = _positions(_ParamColumns)
#: ``{name: column}`` of :data:`PARAMS`, for names known at run time.
PARAM_INDEX = PAR._asdict()

#: Scalar state columns of ``state`` (followed by ``x_k``, ``x̂`` and the delay buffer).
#: ``step`` is the sample counter k (time ``k*dt``); ``diverged`` is 0/1 and
#: ``diverged_step`` the k at which it happened; ``n_samples``..``max_abs_e`` accumulate
#: the metrics over the samples taken (true tracking error, u, v, measured error).
#: ``sin_theta``..``dist_im`` are the carried transcendentals at sample k (module
#: docstring): :math:`\sin\theta_k`, :math:`\cos\theta_k`, the reference's unit phasor and
#: the :math:`T_{dist}` phasor. ``n_at_bound`` counts the samples whose total residual
#: reached ``residual_limit``.
STATE = (
    "step",
    "theta",
    "omega",
    "backlash_state",
    "diverged",
    "diverged_step",
    "n_samples",
    "sum_e2",
    "sum_u2",
    "sum_v2",
    "max_abs_e",
    "sum_e_meas2",
    "sin_theta",
    "cos_theta",
    "ref_re",
    "ref_im",
    "dist_re",
    "dist_im",
    "n_at_bound",
)
#: The view of :data:`STATE`: ``ST.<name>`` is the row of ``X`` (column of ``state.x``).
_StateRows = collections.namedtuple("_StateRows", STATE)
ST = _positions(_StateRows)
#: ``{name: row}`` of :data:`STATE`, for names known at run time.
STATE_INDEX = ST._asdict()
#: Rows of :data:`STATE`; the controller state ``x_k`` starts at this row of ``X``.
N_STATE = len(STATE)

#: Observer readouts (rows of ``Co``): ŵ, the rate estimate ẏ̂, the predicted output ŷ
#: and the resonant modes' part of ŵ (:meth:`dob_env.model.observer.AugmentedSystem.readouts`).
N_READOUTS = 4

#: Signals at a sampling instant t_k, columns of ``sig`` and of recorded trajectories.
#: ``e`` is the measured error ``y_ref - y_meas`` the controller uses, ``e_true`` the
#: tracking error ``y_ref - theta``; ``torque`` is the actuator output T_in held on
#: ``[t_k, t_k + dt)``; ``ydot_hat`` the observer's rate estimate, ``y_hat`` its predicted
#: output (the innovation is ``y_meas - y_hat``) and ``w_hat_modes`` the resonant modes'
#: part of ŵ (all 0 without DOB); ``residual`` the total residual (feedforward + r).
SIGNALS = (
    "t",
    "y_ref",
    "theta",
    "omega",
    "y_meas",
    "e",
    "e_true",
    "u",
    "w_hat",
    "v",
    "torque",
    "t_dist",
    "ydot_hat",
    "residual",
    "y_hat",
    "w_hat_modes",
    "ydot_ref",
    "yddot_ref",
)
#: The view of :data:`SIGNALS`: ``SIG.<name>`` is the column of ``sig`` (row of ``SG``).
_SignalColumns = collections.namedtuple("_SignalColumns", SIGNALS)
SIG = _positions(_SignalColumns)
#: ``{name: column}`` of :data:`SIGNALS`, for names known at run time.
SIGNAL_INDEX = SIG._asdict()

#: Per-sample work rows of ``T`` (:func:`work_sizes`); after them ``T`` holds a copy
#: of the :data:`STATE` rows with ``x_k`` and ``x̂`` (from row :func:`t_state_row`) and
#: of the :data:`SIGNALS` (from :func:`t_signal_row`) for the duration of a call.
WORK = (
    "active",
    "y",
    "e",
    "e_true",
    "y_ref",
    "u",
    "w_hat",
    "ydot_hat",
    "v_obs",
    "v",
    "t_in",
    "td0",
    "td_half",
    "td1",
    "z1_re",
    "ok",
    "sin_a",
    "flag",
    "offset",
    "k1",
    "k2",
    "k3",
    "k4",
    "t2",
    "t3",
    "t4",
    "th_new",
    "om_new",
    "sin_new",
    "cos_new",
    "residual",
    "ring_pos",
    "noise",
    "r_total",
    "at_bound",
    "y_hat",
    "w_hat_modes",
    "ff_shift",
    "x_y_ref",
    "x_y_ref_lag",
    "x_ff_lin",
    "x_ff_shift",
    "x_dK_N",
    "x_ydot_ref",
    "x_yddot_ref",
    "x_td0",
    "x_td_half",
    "x_td1",
)
#: The view of :data:`WORK`: ``WK.<name>`` is the row of a work-space chunk of ``T``.
_WorkRows = collections.namedtuple("_WorkRows", WORK)
WK = _positions(_WorkRows)
#: ``{name: row}`` of :data:`WORK`, for names known at run time.
WORK_INDEX = WK._asdict()

#: Rows of the per-sample table ``EX`` (:func:`dob_env.sim.exogenous.exogenous_tables`).
EXO_ROWS = ("y_ref", "ff_lin", "ff_shift", "dK_N", "ydot_ref", "yddot_ref")
#: The view of :data:`EXO_ROWS`: ``EXO.<name>`` is the row of ``EX``.
_ExoRows = collections.namedtuple("_ExoRows", EXO_ROWS)
EXO = _positions(_ExoRows)


def t_state_row(n_ctrl: int, n_obs: int) -> int:
    """First row of ``T`` holding the state copy (same order as ``X``)."""
    return len(WORK)


def t_signal_row(n_ctrl: int, n_obs: int) -> int:
    """First row of ``T`` holding the signals copy."""
    return len(WORK) + N_STATE + n_ctrl + n_obs


def const_rows(n_ctrl: int, n_obs: int) -> tuple[int, int, int, int]:
    """Row offsets of the per-env constants: ``(Kd, Od, Co, total)`` after :data:`PARAMS`.

    ``Kd`` is ``[[A_d, B_d], [C, D]]`` of the controller row by row (``(n_k+1)^2`` rows),
    ``Od`` the observer ``[A_d, B_d]`` row by row (``n_o (n_o+2)`` rows), ``Co`` the
    :data:`N_READOUTS` readouts (``N_READOUTS n_o`` rows), then their feedthroughs from the
    measured angle (:data:`N_READOUTS` rows from :func:`feedthrough_row`; 0 for the paper's
    ZOH observer, see :class:`dob_env.model.discrete.DiscreteObserver`).
    """
    kd0 = len(PARAMS)
    od0 = kd0 + (n_ctrl + 1) ** 2
    co0 = od0 + n_obs * (n_obs + 2)
    return kd0, od0, co0, co0 + N_READOUTS * (n_obs + 1)


def feedthrough_row(n_ctrl: int, n_obs: int) -> int:
    """First row of the readouts' feedthroughs :math:`f` (:func:`const_rows`)."""
    return const_rows(n_ctrl, n_obs)[2] + N_READOUTS * n_obs
