"""The layout of ``dob_env``, ``agents`` and ``train`` shows the architecture, and these tests
keep it so. Every module of the three packages is covered.

- floors: ``dob_env`` < ``agents`` < ``train.io`` < ``train.evaluation`` < the workflows
  ``train.{training, bench, certify, reproduce, synth, export}`` < ``train.cli``
  (:data:`ALLOWED`). Inside ``dob_env``: ``model`` imports only the base modules (errors,
  units, config, resources, files, memory, plain); ``analysis`` adds ``model``; ``synthesis`` adds
  ``analysis``; ``sim`` uses ``model`` only; ``envs`` may use everything; nothing in
  ``dob_env`` imports ``agents`` or ``train``, nothing in ``agents`` imports ``train``. The
  workflows do not import each other, but for the bench's certificate cells
  (``train.bench`` imports ``train.certify``); only ``train.cli`` names command-line flags;
- no module imports a private name (``_x``) of another module;
- no import cycle between modules; an import
  inside a function is a lazy import of a heavy or optional third-party module
  (:data:`LAZY_ALLOWED`: torch, SB3, python-control, matplotlib, ...), or one of the few
  project imports :data:`LAZY_PROJECT` lists with the start-up each saves, never anything
  else. ``dob``'s command table (``train/cli/__init__.py``) imports the chosen sub-command's
  module by name (``importlib``), so ``dob --help`` imports none of them;
- a package re-exports lazily (:mod:`dob_env.lazy`, PEP 562): its ``__all__`` lists exactly
  its eager and lazy names, and every lazy name resolves;
- every module and package has ``__all__``, and every name in it exists;
- the bench's columns are one table (:data:`train.evaluation.columns.BENCH_COLUMNS`): no
  other module spells a header of ``results.csv`` or of the report's table of the headline
  scenarios.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

from dob_env.lazy import lazy_names
from train.evaluation.columns import BENCH_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "dob_env"
#: The project's packages, each covered module by module.
PROJECT = ("dob_env", "agents", "train")

BASE = {
    "dob_env.errors",
    "dob_env.units",
    "dob_env.config",
    "dob_env.resources",
    "dob_env.lazy",
    "dob_env.files",
    "dob_env.memory",
    "dob_env.plain",
}
#: Third-party modules a function may import on first use: heavy to import (seconds of
#: start-up: torch, SB3, python-control, matplotlib, SciPy's signal and optimize, optuna,
#: numba and its LLVM binding llvmlite) or optional extras (pygame, cvxpy, cma). Submodules
#: count (``matplotlib.pyplot``).
LAZY_ALLOWED = frozenset(
    {
        "torch",
        "stable_baselines3",
        "sb3_contrib",
        "control",
        "slycot",
        "matplotlib",
        "scipy.signal",
        "scipy.optimize",
        "optuna",
        "numba",
        "llvmlite",
        "pygame",
        "cvxpy",
        "cma",
        # optional extras, imported where they are used: gymnasium (0.6 s: an agent is
        # loaded without it), the ONNX runtimes (the onnx extra), rliable (the stats extra),
        # sqlalchemy (optuna's database storage), threadpoolctl (a worker runs without it)
        "gymnasium",
        "onnx",
        "onnxruntime",
        "onnxscript",
        "rliable",
        "sqlalchemy",
        "threadpoolctl",
    }
)
#: The project imports a function may make on first use, ``(module, imported module)``,
#: each because start-up needs it lazy. Anything else is imported at the top of its module.
LAZY_PROJECT = {
    # python-control (1.2 s, through dob_env.analysis.lifted): `dob agents` and every agent
    # load start without it; only a policy's Jacobian or a gain agent's task needs it
    ("agents.learned", "agents.jacobian"): "python-control for `dob agents`",
    ("agents.learned", "dob_env.envs.gain"): "python-control for `dob agents`",
    ("agents.onnx_agent", "dob_env.envs.gain"): "python-control for `dob agents`",
    # dob_env.envs.sb3 imports SB3 (and torch) at its top: `dob train --help` starts without
    ("train.training.run", "dob_env.envs.sb3"): "SB3 and torch for `dob train --help`",
    ("train.training.run", "agents.asymmetric"): "SB3 and torch for `dob train --help`",
    # agents.spectral imports torch and agents.jacobian (python-control) at its top
    ("train.training.run", "agents.spectral"): "torch and python-control for `dob train --help`",
}
#: Floor of each module (by its first dotted components) -> floors it may import.
ALLOWED = {
    "base": {"base"},
    "model": {"base", "model"},
    "analysis": {"base", "model", "analysis"},
    "designs": {"base", "model"},
    "synthesis": {"base", "model", "analysis", "designs", "synthesis"},
    "sim": {"base", "model", "sim"},
    "envs": {"base", "model", "analysis", "designs", "synthesis", "sim", "envs"},
}
DOB_ENV = set(ALLOWED)
ALLOWED["agents"] = DOB_ENV | {"agents"}
ALLOWED["train.io"] = DOB_ENV | {"train.io"}
ALLOWED["train.evaluation"] = ALLOWED["agents"] | {"train.io", "train.evaluation"}
#: The workflows: one floor, above the evaluator; none imports another but ``bench`` (which
#: shows each agent's certificate) ``certify``.
WORKFLOWS = ("training", "bench", "certify", "reproduce", "synth", "export")
for _w in WORKFLOWS:
    ALLOWED[f"train.{_w}"] = ALLOWED["train.evaluation"] | {f"train.{_w}"}
ALLOWED["train.bench"] |= {"train.certify"}
ALLOWED["train.cli"] = set(ALLOWED) | {"train.cli"}


def _modules() -> dict[str, Path]:
    out = {}
    paths = [p for package in PROJECT for p in sorted((ROOT / package).rglob("*.py"))]
    for path in paths:
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if any(p.startswith("_") and p != "__init__" for p in parts):
            continue  # _configs and the like
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _floor(module: str) -> str | None:
    if module in PROJECT:
        return None  # a top package re-exports its modules
    if module in BASE:
        return "base"
    parts = module.split(".")
    if parts[0] == "agents":
        return "agents"
    if parts[0] == "train":
        return ".".join(parts[:2])
    return parts[1]


#: The floor of each top package as an import target: it re-exports its whole tree.
PACKAGE_FLOOR = {"dob_env": "envs", "agents": "agents", "train": "train.cli"}


def _target_floor(module: str) -> str | None:
    return PACKAGE_FLOOR[module] if module in PROJECT else _floor(module)


def _runtime_imports(tree: ast.Module):
    """Import nodes executed at import time (module level, not under TYPE_CHECKING)."""
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for sub in ast.walk(node):
            if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                break
            if isinstance(sub, ast.Import | ast.ImportFrom):
                yield sub


def _targets(node: ast.Import | ast.ImportFrom) -> list[tuple[str, str | None]]:
    """``(module, imported name or None)`` of every dob_env-internal target of ``node``."""
    if isinstance(node, ast.Import):
        return [(a.name, None) for a in node.names]
    if node.level or not node.module:
        return [(f"<relative>.{node.module}", None)]
    out = []
    for a in node.names:
        sub = f"{node.module}.{a.name}"
        out.append((sub, None) if sub in MODULES else (node.module, a.name))
    return out


def _edges(module: str) -> dict[str, list[tuple[str, str | None, int]]]:
    tree = ast.parse(MODULES[module].read_text())
    edges: dict[str, list] = {}
    for node in _runtime_imports(tree):
        for target, name in _targets(node):
            if target.split(".")[0] in PROJECT or target.startswith("<"):
                edges.setdefault(target, []).append((target, name, node.lineno))
    return edges


GRAPH = {m: _edges(m) for m in MODULES}


def _all_targets(module: str) -> set[str]:
    """Project modules ``module`` imports anywhere: at its top, in a function, for typing."""
    out = set()
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        if isinstance(node, ast.Import | ast.ImportFrom):
            out |= {t for t, _ in _targets(node) if t in MODULES}
    return out


def test_every_floor_imports_only_the_floors_below_it():
    bad = []
    for module, edges in GRAPH.items():
        floor = _floor(module)
        if floor is not None and floor not in ALLOWED:
            bad.append(f"{module} is on no floor ({floor})")
            continue
        for target in edges:
            if target.startswith("<"):
                bad.append(f"{module} imports {target}")
            elif floor is not None and _target_floor(target) not in ALLOWED[floor]:
                bad.append(f"{module} ({floor}) imports {target} ({_target_floor(target)})")
    assert not bad, "\n".join(bad)


def test_no_module_imports_a_private_name_of_another():
    bad = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in PROJECT:
                bad += [
                    f"{module}:{node.lineno} imports {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.endswith("__")
                ]
            if isinstance(node, ast.Import):
                bad += [
                    f"{module}:{node.lineno} imports {a.name}"
                    for a in node.names
                    if any(p.startswith("_") for p in a.name.split("."))
                ]
    assert not bad, "\n".join(bad)


def _lazy_allowed(module: str) -> bool:
    parts = module.split(".")
    return any(".".join(parts[:k]) in LAZY_ALLOWED for k in range(1, len(parts) + 1))


def test_no_import_cycle():
    # every import counts, a lazy one too: a cycle hidden in a function is still a cycle
    graph = {m: _all_targets(m) for m in MODULES}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycle = [*stack[stack.index(t) :], t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m)


def test_functions_import_only_heavy_or_optional_third_party_modules():
    hidden = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom):
                    base = ("." * node.level) + (node.module or "")
                    targets = [
                        base if _lazy_allowed(base) else f"{base}.{a.name}" for a in node.names
                    ]
                elif isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                else:
                    continue
                if isinstance(node, ast.ImportFrom) and (module, base) in LAZY_PROJECT:
                    continue
                if not all(_lazy_allowed(t) for t in targets):
                    hidden.append(f"{module}:{node.lineno} {ast.unparse(node)}")
    assert not hidden, "\n".join(hidden)


def test_the_allow_list_of_lazy_imports_names_no_project_module():
    assert not [m for m in LAZY_ALLOWED if m.split(".")[0] in PROJECT]
    # each lazy project import is one a module makes, and still makes lazily
    for module, target in LAZY_PROJECT:
        assert target in MODULES and module in MODULES, (module, target)
        assert target not in GRAPH[module], f"{module} imports {target} at its top"


def _flag_strings(tree: ast.Module) -> list[tuple[int, str]]:
    """String constants that are a long command-line flag (``"--out"``) of the module."""
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and len(node.value) > 2
        and node.value.startswith("--")
        and node.value[2:].replace("-", "").isalpha()
    ]


#: Where a flag may be named: the command line. Everything else under ``train`` (the
#: workflows, the evaluator, the file helpers) names its own arguments, and the CLI maps
#: them to its flags (:func:`train.cli.flags.named_by_flags`).
FLAG_FREE = ("train.",)
FLAG_OWNER = "train.cli"
#: ... but for these, with the reason.
FLAG_NAMING = {
    # its errors are pinned with their flag by the tests that call it directly
    # (tests/test_bench_journal_rows.py, tests/test_full_disk.py)
    "train.bench.journal": "--resume and --out in the journal's errors",
    # check_jobs is pinned with its flag by tests/test_bench_pool.py, which calls it
    "train.evaluation.workers": "--jobs in check_jobs' error",
    # load_latest is pinned with its flag by tests/test_run_folders.py, which calls it
    "train.training.checkpoint": "--resume in load_latest's errors",
}


def test_only_the_cli_names_command_line_flags():
    named = [
        f"{m}:{line} {text!r}"
        for m, path in MODULES.items()
        if m.startswith(FLAG_FREE)
        and not (m == FLAG_OWNER or m.startswith(f"{FLAG_OWNER}."))
        and m not in FLAG_NAMING
        for line, text in _flag_strings(ast.parse(path.read_text()))
    ]
    assert not named, "\n".join(named)


#: Helpers written once, in :mod:`dob_env.errors` (``check_int``, ``is_integer``,
#: ``is_number``, ...), :mod:`dob_env.plain` (``to_plain``, ``finite_or_none``) and
#: :mod:`dob_env.files` (``fsync_dir``, ``fsync_file``): no module defines a private copy
#: under these names.
ONE_HOME = frozenset(
    {
        "_check_int",
        "_check_count",
        "_int",
        "_plain",
        "_fsync_dir",
        "_fsync_file",
        "_callback_base",
        "_is_number",
    }
)
#: A hand-written integer check, ``isinstance(x, bool) or not isinstance(x, int)`` or
#: ``isinstance(x, int) and not isinstance(x, bool)`` (NumPy's types too, across lines):
#: :func:`dob_env.errors.check_int` and :func:`dob_env.errors.is_integer` say it once.
INTEGER_CHECK = re.compile(
    r"isinstance\(\s*([\w.]+)\s*,\s*bool[^)]*\)\s*or\s+not\s+isinstance\(\s*\1\s*,"
    r"\s*int(\s*\|\s*np\.integer)?\s*\)"
    r"|isinstance\(\s*([\w.]+)\s*,\s*int(\s*\|\s*np\.integer)?\s*\)\s*and\s+not\s+"
    r"isinstance\(\s*\3\s*,\s*bool"
)
#: Where the integer checks live.
VALIDATORS = "dob_env.errors"


def test_no_module_defines_its_own_copy_of_a_shared_helper():
    copies = [
        f"{m}:{node.lineno} {node.name}"
        for m, path in MODULES.items()
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name in ONE_HOME
    ]
    assert not copies, "\n".join(copies)


def test_integers_are_checked_by_the_shared_validators_only():
    hand_written = []
    for m, path in MODULES.items():
        if m == VALIDATORS:
            continue
        text = path.read_text()
        hand_written += [
            f"{m}:{text.count(chr(10), 0, hit.start()) + 1} {hit.group(0)!r}"
            for hit in INTEGER_CHECK.finditer(text)
        ]
    assert not hand_written, "\n".join(hand_written)


PACKAGES = sorted(m for m, p in MODULES.items() if p.name == "__init__.py")


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_all_lists_exactly_its_eager_and_lazy_names(package):
    mod = importlib.import_module(package)
    tree = ast.parse(MODULES[package].read_text())
    eager = set()
    for node in _runtime_imports(tree):
        eager |= {(a.asname or a.name).split(".")[0] for a in node.names}
    eager |= {
        t.id
        for node in tree.body
        if isinstance(node, ast.Assign)
        for t in node.targets
        if isinstance(t, ast.Name)
    }
    eager |= {
        node.target.id
        for node in tree.body
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
    }
    eager |= {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)}
    lazy = set(lazy_names(MODULES[package]))
    public = (eager | lazy) - {"TYPE_CHECKING", "attach"}
    assert set(mod.__all__) <= public, (
        f"{package}.__all__ names nothing: {set(mod.__all__) - public}"
    )
    missing = lazy - set(mod.__all__)
    assert not missing, f"{package}.__all__ misses lazy names {sorted(missing)}"
    assert set(mod.__all__) <= set(dir(mod))


@pytest.mark.parametrize("module", sorted(MODULES))
def test_every_module_declares_all_and_its_names_exist(module):
    mod = importlib.import_module(module)
    assert isinstance(getattr(mod, "__all__", None), list | tuple), f"{module} has no __all__"
    missing = [name for name in mod.__all__ if not hasattr(mod, name)]
    assert not missing, f"{module}.__all__ names missing attributes: {missing}"


#: The kernel's layout dicts, keyed by names known only at run time.
_INDEX_DICTS = ("PARAM_INDEX", "STATE_INDEX", "SIGNAL_INDEX", "WORK_INDEX")


def _layout_reads(tree: ast.AST, where: str) -> list[str]:
    """The ways ``tree`` reads the kernel's layout other than through its named views."""
    found, aliases = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module in (
            "dob_env.sim",
            "dob_env.sim.kernel",
            "dob_env.sim.layout",
        ):
            for a in node.names:
                if a.name in ("kernel", "layout"):
                    aliases.add(a.asname or a.name)
                elif a.name[:2] in ("G_", "S_", "P_", "W_"):
                    found.append(f"{where} imports {a.name}")
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and node.attr[:2] in ("G_", "S_", "P_", "W_")
        ):
            found.append(f"{where}:{node.lineno} {node.attr}")
        # a name known when the code is written is an attribute of the view (SIG.y_ref),
        # not a dict lookup copied into a constant, a namespace or a tuple
        if (
            isinstance(node, ast.Subscript)
            and isinstance(node.value, ast.Name)
            and node.value.id in _INDEX_DICTS
            and isinstance(node.slice, ast.Constant)
        ):
            found.append(f"{where}:{node.lineno} {node.value.id}[{node.slice.value!r}]")
        if isinstance(node, ast.Call) and any(
            isinstance(k.value, ast.Name) and k.value.id in _INDEX_DICTS
            for k in node.keywords
            if k.arg is None
        ):
            found.append(f"{where}:{node.lineno} **{_INDEX_DICTS} spread into a call")
    return found


def test_only_the_simulator_uses_the_kernels_column_offsets():
    # outside dob_env/sim, rows and columns are read through the layout's named views
    # (SIG.y_meas, ST.n_samples, PAR.dt) or, for a name known only at run time, the
    # *_INDEX dicts; never through offset constants (G_/S_/P_/W_), a dict lookup of a
    # literal name, or a dict spread into a namespace
    offsets = []
    for folder in PROJECT:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.is_relative_to(PACKAGE / "sim"):
                continue
            tree = ast.parse(path.read_text(), str(path))
            offsets += _layout_reads(tree, str(path.relative_to(ROOT)))
    assert not offsets, offsets


#: The module of the bench's columns: the one place their headers are written.
COLUMNS_MODULE = "train.evaluation.columns"
#: Headers of the table of the headline scenarios that other tables of the report also use
#: for their own columns (the families, all scenarios, the certificates, the verdict).
SHARED_HEADERS = {
    "agent",
    "HF power",
    "HF RMS [N m]",
    "diverged",
    "disk margin: with policy / base",
}


def _string_constants(tree: ast.Module):
    """``(line, text)`` of every string constant, f-strings' literal parts included."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


def _spelled(headers: set[str], cells: bool) -> list[str]:
    """Where a module other than the table spells one of ``headers`` (as a whole string, or
    with ``cells`` as a cell of a piece of a Markdown table: a string that starts or ends
    with ``|``)."""
    out = []
    for m, path in MODULES.items():
        if m == COLUMNS_MODULE:
            continue
        for line, text in _string_constants(ast.parse(path.read_text())):
            if not cells:
                found = {text}
            elif text.strip().startswith("|") or text.strip().endswith("|"):
                found = {c.strip() for c in text.split("|")}
            else:
                continue
            out += [f"{m}:{line} {h!r}" for h in sorted(found & headers)]
    return out


def test_no_module_but_the_table_of_columns_writes_the_csv_header():
    # the CSV's own names (a metric's key is read everywhere: its CI's ends are not)
    headers = {h for c in BENCH_COLUMNS for h in c.csv} - {c.key for c in BENCH_COLUMNS}
    assert {"rms_e_lo", "settled_hi", "sweep_key", "cvar10_settled"} <= headers
    spelled = _spelled(headers, cells=False)
    assert not spelled, "\n".join(spelled)


def test_no_module_but_the_table_of_columns_heads_the_table_of_the_headline_scenarios():
    headers = {h.replace("{scenario}", "") for c in BENCH_COLUMNS for h in c.markdown}
    assert SHARED_HEADERS <= headers and {"‖WuT‖∞ sampled", "correction HF"} <= headers
    spelled = _spelled(headers - SHARED_HEADERS, cells=True)
    assert not spelled, "\n".join(spelled)


@pytest.mark.parametrize(
    "source",
    [
        "from dob_env.sim.kernel import G_T",
        "from dob_env.sim import kernel as k\nx = k.S_TH",
        "from dob_env.sim.kernel import SIGNAL_INDEX\nG = SIGNAL_INDEX['t']",
        "from types import SimpleNamespace\nS = SimpleNamespace(**STATE_INDEX)",
    ],
)
def test_the_layout_rule_catches_each_other_idiom(source):
    assert _layout_reads(ast.parse(source), "example")


def test_the_kernel_layout_has_one_definition():
    # the kernel re-exports the layout module's tables and views, and defines none itself
    from dob_env.sim import kernel, layout

    for name in ("PARAMS", "STATE", "SIGNALS", "WORK", "PAR", "ST", "SIG", "WK", "EXO"):
        assert getattr(kernel, name) is getattr(layout, name)
    tree = ast.parse((PACKAGE / "sim" / "kernel.py").read_text())
    assigned = {
        t.id
        for node in tree.body
        if isinstance(node, ast.Assign)
        for t in node.targets
        if isinstance(t, ast.Name)
    }
    assert not {n for n in assigned if n[:2] in ("G_", "S_", "P_", "W_")}
    for table, view in (("PARAMS", "PAR"), ("STATE", "ST"), ("SIGNALS", "SIG"), ("WORK", "WK")):
        names = getattr(layout, table)
        assert getattr(layout, view)._fields == names
        assert list(getattr(layout, view)) == list(range(len(names)))
