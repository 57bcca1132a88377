"""``results.jsonl`` of ``dob bench``: each row written as it finishes, read back by ``--resume``.

The first line is a header naming the suite (the whole :class:`BenchConfig`, the agents
included) and ``--quick``; each further line is one finished evaluation: its
``dob evaluate`` object, its per-episode settled RMS errors (for the paired
comparisons), and the transient and case2 trace the report and figures use. A line is
appended and flushed to disk as soon as its evaluation ends, so a benchmark stopped at
107 of 117 keeps 107; ``dob bench --resume`` reads them back and runs only the rest. A
line cut by a kill is dropped (and the file cut back to the last whole line).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np

from dob_env.errors import ConfigError, is_number
from dob_env.files import write_error, write_text_atomic
from dob_env.plain import to_plain
from train.bench.config import suite_runs

__all__ = ["JOURNAL", "BenchJournal", "expected_rows", "suite_header"]

#: File name of the journal in the output folder.
JOURNAL = "results.jsonl"


def _array(value) -> np.ndarray:
    """A list written by :func:`~dob_env.plain.to_plain` back to a float array (``None`` as NaN)."""
    return np.array(value, dtype=float)


class BenchJournal:
    """The journal of one ``dob bench`` run in ``out``.

    Parameters
    ----------
    out : str or Path
        The output folder.
    header : dict
        What the rows belong to (suite and ``--quick``); a resumed journal must hold the
        same.
    resume : bool
        Keep the rows of a journal already there (and refuse one of another suite);
        otherwise start a new journal.
    expected : dict, optional
        :func:`expected_rows` of the suite: every row read back must be one of them, with
        its scenario, episodes, seed, settled window and sweep value, and the rows of one
        agent must share its training seeds (else the journal is refused, in one line).

    Attributes
    ----------
    done : dict
        ``{(agent, scenario label): row}`` of the rows read back.
    """

    def __init__(
        self,
        out: str | Path,
        header: dict,
        *,
        resume: bool = False,
        expected: dict[tuple[str, str], dict] | None = None,
    ) -> None:
        self.path = Path(out) / JOURNAL
        self.header = {"dob_bench": 1, **to_plain(header, non_finite_as_none=True)}
        self.expected = expected
        self.done: dict[tuple[str, str], dict] = {}
        self._started = False  # a new journal replaces the old one at its first row
        if resume and self.path.is_file():
            self._read()
            self._started = True

    def _read(self) -> None:
        raw = self.path.read_bytes()
        lines = raw.split(b"\n")
        try:
            header = json.loads(lines[0])
        except ValueError:
            header = None
        if header != self.header:
            raise ConfigError(
                "--resume",
                f"{self.path} holds the rows of another suite, agent list or --quick; run "
                "without --resume to start again, or pass another --out",
            )
        good = len(lines[0]) + 1
        seeds: dict[str, tuple] = {}  # per agent: its training seeds, as its first row says
        for number, line in enumerate(lines[1:], start=2):
            if not line.strip():
                good += len(line) + 1
                continue
            try:
                row = json.loads(line)
            except ValueError:
                break  # a line cut by a kill: it and anything after it run again
            ok = isinstance(row, dict) and all(
                isinstance(row.get(k), str) for k in ("agent", "label")
            )
            if not ok and self.expected is None:
                break
            if self.expected is not None:
                key = (row["agent"], row["label"]) if ok else None
                problem = (
                    "a line that is no row of dob bench"
                    if key is None
                    else _row_problem(row, self.expected.get(key), key in self.done, seeds)
                )
                if problem is not None:
                    raise ConfigError(
                        "--resume",
                        f"{self.path} line {number}: {problem} (a row of another suite, agent "
                        "or --quick); run without --resume to start again, or pass another --out",
                    )
            self.done[(row["agent"], row["label"])] = row
            good += len(line) + 1
        if good < len(raw):
            with open(self.path, "r+b") as f:
                f.truncate(min(good, len(raw)))

    def append(self, row: dict) -> None:
        """Append one finished row and flush it to disk (a full disk: one line, no partial row)."""
        data = (json.dumps(to_plain(row, non_finite_as_none=True)) + "\n").encode()
        if not self._started:
            write_text_atomic(self.path, json.dumps(self.header) + "\n", field="--out")
            self._started = True
        with open(self.path, "ab") as f:
            start = f.tell()
            try:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            except OSError as exc:
                f.truncate(start)
                raise write_error("--out", self.path, exc) from exc
        self.done[(row["agent"], row["label"])] = row

    def rewrite(self, order) -> None:
        """Put the rows in ``order`` (``(agent, label)`` keys; the suite's), atomically.

        Workers finish in any order (``--jobs``) and each row is appended as it finishes,
        so that a kill loses none; once every row is in, this makes the file the same as
        one process writes. Rows not in ``order`` stay, after the others; a journal already
        in order is left alone.
        """
        keys = [k for k in order if k in self.done]
        keys += [k for k in self.done if k not in set(keys)]
        if not self._started or keys == list(self.done):
            return
        lines = [json.dumps(self.header)] + [
            json.dumps(to_plain(self.done[k], non_finite_as_none=True)) for k in keys
        ]
        write_text_atomic(self.path, "\n".join(lines) + "\n", field="--out")
        self.done = {k: self.done[k] for k in keys}

    @staticmethod
    def row(
        entry: dict,
        label: str,
        per_episode: np.ndarray,
        settling: float | None = None,
        trace: tuple[np.ndarray, np.ndarray] | None = None,
        family_trace: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> dict:
        """The journal row of one evaluation."""
        return {
            "agent": entry["agent"],
            "label": label,
            "entry": entry,
            "per_episode": per_episode,
            "settling": None if settling is None else [settling],  # [NaN]: none measured
            "trace": None if trace is None else [trace[0], trace[1]],
            "family_trace": None if family_trace is None else [family_trace[0], family_trace[1]],
        }

    @staticmethod
    def unpack(row: dict):
        """``(entry, per_episode, settling, trace, family_trace)`` of a row read back."""
        settling = row.get("settling")
        if settling is not None:
            settling = math.nan if settling[0] is None else float(settling[0])

        def pair(value):
            return None if value is None else (_array(value[0]), _array(value[1]))

        return (
            row["entry"],
            _array(row["per_episode"]),
            settling,
            pair(row.get("trace")),
            pair(row.get("family_trace")),
        )


def expected_rows(cfg, quick: bool) -> dict[tuple[str, str], dict]:
    """``{(agent, label): what its row holds}`` for every evaluation of the suite ``cfg``.

    What a row must hold: the ``scenario`` label, the ``source`` scenario or distribution,
    the ``episodes``, ``seed`` and ``settle`` of the run (after ``--quick``), and the
    sweep value (``None`` outside a sweep).
    """
    out = {}
    for label, scenario, run, value in suite_runs(cfg, quick):
        want = {
            "scenario": label,
            "source": str(scenario),
            "episodes": run.episodes,
            "seed": run.seed,
            "settle": float(run.settle),
            "sweep": None if value is None else float(value),
        }
        for agent in cfg.agents:
            out[(agent, label)] = want
    return out


def _row_problem(row: dict, want: dict | None, seen: bool, seeds: dict[str, tuple]) -> str | None:
    """What is wrong with a row read back against the suite's ``want`` (``None``: nothing)."""
    agent, label = row["agent"], row["label"]
    who = f"{agent!r} on {label!r}"
    if want is None:
        return f"{who} is no evaluation of this suite"
    if seen:
        return f"{who} is there twice"
    entry = row.get("entry")
    if not isinstance(entry, dict):
        return f"{who} holds no evaluation"
    sweep = entry.get("sweep")
    got = {
        "agent": entry.get("agent"),
        **{k: entry.get(k) for k in ("scenario", "source", "episodes", "seed", "settle")},
        "sweep": sweep.get("value") if isinstance(sweep, dict) else None,
    }
    for k, v in {"agent": agent, **want}.items():
        if got[k] != v or isinstance(got[k], bool):
            return f"{who} has {k} {got[k]!r} where the suite has {v!r}"
    per = row.get("per_episode")
    if not (isinstance(per, list) and per and all(isinstance(p, list) for p in per)):
        return f"{who} holds no per-episode errors"
    lengths = sorted({len(p) for p in per})
    if lengths != [want["episodes"]]:
        return f"{who} has per-episode errors of {lengths} episodes, not {want['episodes']}"
    if not all(v is None or is_number(v) for p in per for v in p):
        return f"{who} has per-episode errors that are not numbers"
    trained = entry.get("training_seeds")
    mine = (len(per), tuple(trained) if isinstance(trained, list) else None)
    if seeds.setdefault(agent, mine) != mine:
        first = seeds[agent]
        return (
            f"{who} is of {mine[0]} agent(s) with training seeds {mine[1]}, the rows before of "
            f"{first[0]} with {first[1]}"
        )
    return None


def suite_header(cfg, quick: bool) -> dict:
    """The journal header of a suite and ``--quick``."""
    return {"suite": dataclasses.asdict(cfg), "quick": bool(quick)}
