"""A user's controller as an agent: ``--agent package.module:attribute`` (or ``file.py:attribute``).

The attribute is a class or a factory (called without arguments) that returns an object
with the :class:`~agents.base.Agent` protocol; it need not subclass :class:`Agent`:

* ``predict(observation, state=None, episode_start=None, deterministic=True)`` returning
  ``(actions, state)``: a batch ``(n, obs_dim)`` of observations to actions ``(n,
  action_dim)`` (or ``(n,)`` for one action each), in ``[-1, 1]`` for a residual agent;
* ``kind`` (optional, default ``"residual"``): ``"residual"`` or ``"gain"`` (a gain agent
  also needs ``task(scenario)``, as :class:`agents.learned.SB3Agent` has);
* ``env_kwargs`` (optional, default ``{}``: the env's own defaults): the loop it runs on,
  arguments of ``dob_env/BacklashPendulumResidual-v1`` such as ``base``, ``controller``,
  ``action_scale`` (``scenario`` excluded);
* ``classical`` (optional, default ``False``): ``True`` for a classical design (nothing
  learned or tuned on episodes), which ``dob bench`` then reports as a classical row and
  may pick as the strongest classical row;
* optional ``obs_dim``, ``action_dim``, ``description``, ``recurrent`` (it keeps a memory
  in ``state``), ``observation_jacobian(obs)`` (then ``dob certify`` can measure its loop)
  and ``network()``.

Importing a module runs its code, so :func:`load_plugin` imports only with ``trust=True``
(``--trust``), as a model zip from elsewhere is unpickled only then. The module is looked
up on ``sys.path`` with the current directory first, as ``uvicorn`` and ``gunicorn`` do
for their ``module:attribute`` specs, so ``examples.my_controller:PDCorrection`` works from
the repository root; ``path/to/file.py:attribute`` imports that file.

Every bad form is one :class:`~dob_env.errors.ConfigError` naming ``agent`` and the spec:
a missing module or attribute, an object without the protocol, bad ``kind``,
``classical`` or ``env_kwargs``, and, while it runs, an observation of a size it did not declare, actions
of the wrong shape or not finite, and an exception inside ``predict``
(:class:`PredictError`; :mod:`train.evaluation.evaluate` adds the episode's seed and the step).
The agent's name is its spec string, so the bench's journal and tables key it as they key
a registered name.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import KINDS, Agent
from dob_env.envs.residual_task import ResidualSettings
from dob_env.errors import ConfigError, DobEnvError, is_integer
from dob_env.files import sha256_file

__all__ = ["PLUGIN_SPEC", "PluginAgent", "PredictError", "is_plugin_spec", "load_plugin"]

#: ``package.module:attribute`` (dotted names on both sides).
PLUGIN_SPEC = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
#: ``path/to/file.py:attribute``.
FILE_SPEC = re.compile(r"^(?P<file>.+\.py):(?P<attr>[A-Za-z_]\w*(\.[A-Za-z_]\w*)*)$")


def is_plugin_spec(text: str) -> bool:
    """Whether ``text`` has the form ``package.module:attribute`` or ``file.py:attribute``."""
    return bool(PLUGIN_SPEC.match(text) or FILE_SPEC.match(text))


class PredictError(ConfigError):
    """A plugin's ``predict`` failed or returned actions of the wrong shape.

    Attributes
    ----------
    spec : str
        The agent's spec.
    what : str
        What went wrong.
    rows : tuple of int or None
        The rows of the batch it concerns (``None``: not known, the whole batch).
    step : int
        Control steps since the episode started (as the agent counted them).
    """

    def __init__(self, spec: str, what: str, rows: tuple[int, ...] | None, step: int) -> None:
        self.spec, self.what, self.rows, self.step = spec, what, rows, step
        super().__init__("agent", f"{spec}: {what} at control step {step}")

    def located(self, seeds: list[int], step: int | None, dt: float = 0.0) -> ConfigError:
        """The error naming the episode (by its seed) and the step.

        Parameters
        ----------
        seeds : list of int
            The seed of each row of the batch ``predict`` saw.
        step : int or None
            The control step of the episode (``None``: a decision before the episode).
        dt : float
            The control period [s].
        """
        rows = self.rows
        if len(seeds) == 1 or (rows is not None and len(rows) == 1):
            where = f"the episode of seed {seeds[rows[0] if rows else 0]}"
        elif rows is not None and len(rows) == len(seeds):
            where = f"every episode (seeds {seeds[0]}-{seeds[-1]})"
        elif rows:
            where = f"the episodes of seeds {[seeds[r] for r in rows[:5]]}"
        else:
            where = f"one of the episodes of seeds {seeds[0]}-{seeds[-1]}"
        when = (
            "before the episode (its design)"
            if step is None
            else f"at control step {step} (t = {step * dt:.3f} s)"
        )
        return ConfigError("agent", f"{self.spec}: {self.what} {when} of {where}")


def _one_line(exc: BaseException) -> str:
    """``Type: message``, the message's first line (the CLI prints one line)."""
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")


def _import_file(spec: str, file: str):
    """The module of ``file`` (a ``.py`` path), imported under a name of its own."""
    path = Path(file)
    if not path.is_file():
        raise ConfigError("agent", f"{spec}: no file {path}")
    name = "dob_plugin_" + "".join(c if c.isalnum() else "_" for c in str(path.resolve()))
    if name in sys.modules:
        return sys.modules[name]
    loader_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[name] = module
    try:
        loader_spec.loader.exec_module(module)
    except Exception as exc:  # the module's own code: SyntaxError, ImportError, anything
        del sys.modules[name]
        raise ConfigError("agent", f"{spec}: importing {path} raised {_one_line(exc)}") from exc
    return module


def _import(spec: str):
    match = FILE_SPEC.match(spec)
    if match:
        module = _import_file(spec, match["file"])
        return _attribute(spec, module, match["file"], match["attr"])
    module_name, attr = spec.split(":", 1)
    cwd = str(Path.cwd())
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if module_name == missing or module_name.startswith(missing + "."):
            raise ConfigError(
                "agent", f"{spec}: no module named {missing!r} (on sys.path or in {cwd})"
            ) from exc
        raise ConfigError(
            "agent", f"{spec}: importing {module_name} failed: no module named {missing!r}"
        ) from exc
    except Exception as exc:  # the module's own code: SyntaxError, anything it raises
        raise ConfigError(
            "agent", f"{spec}: importing {module_name} raised {_one_line(exc)}"
        ) from exc
    finally:
        if added:
            sys.path.remove(cwd)
    return _attribute(spec, module, module_name, attr)


def _attribute(spec: str, module, module_name: str, attr: str):
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError("agent", f"{spec}: module {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj, getattr(module, "__file__", None)


def _check_env_kwargs(spec: str, env_kwargs: Any) -> dict[str, Any]:
    if not isinstance(env_kwargs, Mapping) or not all(isinstance(k, str) for k in env_kwargs):
        raise ConfigError("agent", f"{spec}: env_kwargs must be a mapping of argument names")
    kwargs = dict(env_kwargs)
    if "scenario" in kwargs:
        raise ConfigError("agent", f"{spec}: env_kwargs must not hold 'scenario' (the bench's)")
    try:
        ResidualSettings.from_kwargs("case2", **kwargs)
    except DobEnvError as exc:
        raise ConfigError("agent", f"{spec}: env_kwargs: {exc}") from exc
    return kwargs


def _check_predict(spec: str, obj: Any) -> None:
    predict = getattr(obj, "predict", None)
    if not callable(predict):
        raise ConfigError(
            "agent",
            f"{spec}: {type(obj).__name__} has no predict(observation, state, episode_start, "
            "deterministic) method (the Agent protocol, agents/base.py)",
        )
    try:
        sig = inspect.signature(predict)
    except (TypeError, ValueError):  # a builtin without a signature: tried when called
        return
    try:
        sig.bind(np.zeros((1, 1)), None, None, True)
    except TypeError as exc:
        raise ConfigError(
            "agent",
            f"{spec}: its predict{sig} does not take (observation, state, episode_start, "
            f"deterministic): {exc}",
        ) from exc


def _positive_int(spec: str, name: str, value: Any) -> int | None:
    if value is None:
        return None
    if not (is_integer(value) and value >= 1):
        raise ConfigError("agent", f"{spec}: {name} must be an integer >= 1, got {value!r}")
    return int(value)


class PluginAgent(Agent):
    """A user's controller behind the checks of the :class:`~agents.base.Agent` protocol.

    Parameters
    ----------
    spec : str
        ``package.module:attribute``: the agent's name.
    plugin : object
        What the attribute made (see the module docstring).
    source : str or Path, optional
        The file of its module: its SHA-256 is the agent's :attr:`model_files`, so a
        certificate names the code it measured.
    """

    def __init__(self, spec: str, plugin: Any, source: str | Path | None = None) -> None:
        _check_predict(spec, plugin)
        kind = getattr(plugin, "kind", "residual")
        if kind not in KINDS:
            raise ConfigError("agent", f"{spec}: kind must be one of {list(KINDS)}, got {kind!r}")
        if kind == "gain" and not callable(getattr(plugin, "task", None)):
            raise ConfigError("agent", f"{spec}: a gain agent needs task(scenario)")
        description = getattr(plugin, "description", None) or (type(plugin).__doc__ or "")
        super().__init__(spec, " ".join(str(description).split("\n\n")[0].split()))
        classical = getattr(plugin, "classical", False)
        if not isinstance(classical, bool | np.bool_):
            raise ConfigError(
                "agent", f"{spec}: classical must be True or False, got {classical!r}"
            )
        self.kind = kind
        self.classical = bool(classical)
        self.plugin = plugin
        self._env = _check_env_kwargs(spec, getattr(plugin, "env_kwargs", {}))
        self._obs_dim = _positive_int(spec, "obs_dim", getattr(plugin, "obs_dim", None))
        self._action_dim = _positive_int(spec, "action_dim", getattr(plugin, "action_dim", 1))
        #: Whether it keeps a memory: declared (``recurrent``), or seen in a returned state.
        self.recurrent = bool(getattr(plugin, "recurrent", False))
        self._step = 0
        self._files = {}
        if source is not None and Path(source).is_file():
            self._files = {Path(source).name: sha256_file(source)}

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self._env)

    @property
    def obs_dim(self) -> int | None:
        return self._obs_dim

    @property
    def model_files(self) -> dict[str, str]:
        """``{module file name: SHA-256}`` of the code it was imported from."""
        return dict(self._files)

    @property
    def action_dim(self) -> int:
        return self._action_dim

    def task(self, scenario):
        """Gain agents: the plugin's gain task for ``scenario``."""
        return self.plugin.task(scenario)

    def _call(self, obs, state, episode_start, deterministic):
        try:
            out = self.plugin.predict(obs, state, episode_start, deterministic)
        except DobEnvError:
            raise
        except Exception as exc:
            return None, exc
        return out, None

    def _fail(self, what: str, rows=None) -> PredictError:
        return PredictError(self.name, what, None if rows is None else tuple(rows), self._step)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs[None, :] if single else obs
        n = batch.shape[0]
        if episode_start is not None and np.all(episode_start):
            self._step = 0
        if self._obs_dim is not None and batch.shape[1:] != (self._obs_dim,):
            raise self._fail(
                f"expects observations of size {self._obs_dim} (its obs_dim), the env gives "
                f"{batch.shape[1:]}",
                range(n),
            )
        out, exc = self._call(observation, state, episode_start, deterministic)
        if exc is not None:
            rows = None
            if n > 1 and state is None:  # memoryless so far: find the episode it fails on
                starts = None if episode_start is None else np.asarray(episode_start)
                for r in range(n):
                    one = None if starts is None else starts[r : r + 1]
                    if self._call(batch[r : r + 1], None, one, deterministic)[1] is not None:
                        rows = (r,)
                        break
            elif n == 1:
                rows = (0,)
            raise self._fail(f"predict raised {_one_line(exc)}", rows) from exc
        if not (isinstance(out, tuple) and len(out) == 2):
            raise self._fail(
                f"predict must return (actions, state), got {type(out).__name__}", range(n)
            )
        actions, new_state = out
        if new_state is not None:
            self.recurrent = True
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise self._fail(f"its actions are not numbers ({err})", range(n)) from err
        d = self._action_dim
        want = (d,) if single else (n, d)
        accepted = {(n, d)} | ({(n,)} if d == 1 else set())
        if single:
            accepted |= {(d,)} | ({()} if d == 1 else set())
        if a.shape not in accepted:
            raise self._fail(f"actions of shape {a.shape}, expected {want}", range(n))
        a = a.reshape(want)
        bad = ~np.all(np.isfinite(a.reshape(-1, d)), axis=1)
        if bad.any():
            raise self._fail("actions that are not finite", np.flatnonzero(bad))
        self._step += 1
        return a.astype(np.float32), new_state

    @property
    def not_certifiable(self) -> str | None:
        """Why ``dob certify`` cannot measure its loop (``None``: it can)."""
        if self.recurrent:
            return "a controller with memory adds states the lifted loop does not model"
        if not callable(getattr(self.plugin, "observation_jacobian", None)):
            return "a controller without observation_jacobian (dob certify linearizes it)"
        return None

    def observation_jacobian(self, observation) -> np.ndarray:
        """The plugin's own ``observation_jacobian`` (else: not differentiable)."""
        if self.recurrent:
            raise ConfigError("agent", f"{self.name}: a controller with memory has no Jacobian")
        jac = getattr(self.plugin, "observation_jacobian", None)
        if jac is None:
            return super().observation_jacobian(observation)
        return np.asarray(jac(observation), dtype=float)

    def network(self):
        """The plugin's ``network()`` (``None``: no weights, no Lipschitz bound)."""
        net = getattr(self.plugin, "network", None)
        return None if net is None else net()


def load_plugin(spec: str, *, trust: bool = False) -> PluginAgent:
    """Import ``package.module:attribute`` and make the agent it describes.

    Parameters
    ----------
    spec : str
    trust : bool
        Required: importing a module runs its code.

    Raises
    ------
    ConfigError
        Naming ``trust`` without ``trust=True``; ``agent`` for every bad form (module
        docstring).
    """
    if not trust:
        raise ConfigError(
            "trust",
            f"{spec} is a controller of your own (module:attribute); importing it runs its "
            "code, so pass --trust (trust=True) if you trust it",
        )
    attr, source = _import(spec)
    if isinstance(attr, Agent):
        obj = attr
    elif callable(attr):
        try:
            obj = attr()
        except DobEnvError:
            raise
        except Exception as exc:
            raise ConfigError("agent", f"{spec}: calling it raised {_one_line(exc)}") from exc
    else:
        raise ConfigError(
            "agent",
            f"{spec}: expected a class or a factory returning an agent, got an object of "
            f"type {type(attr).__name__}",
        )
    return PluginAgent(spec, obj, source)
