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
from typing import Any

import numpy as np

from dob_env.errors import ConfigError
from dob_env.files import write_error, write_text_atomic

__all__ = ["JOURNAL", "BenchJournal", "suite_header"]

#: File name of the journal in the output folder.
JOURNAL = "results.jsonl"


def _plain(value: Any) -> Any:
    """JSON-ready: arrays to lists, NaN and infinities to ``None``."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _array(value) -> np.ndarray:
    """A list written by :func:`_plain` back to a float array (``None`` as NaN)."""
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

    Attributes
    ----------
    done : dict
        ``{(agent, scenario label): row}`` of the rows read back.
    """

    def __init__(self, out: str | Path, header: dict, *, resume: bool = False) -> None:
        self.path = Path(out) / JOURNAL
        self.header = {"dob_bench": 1, **_plain(header)}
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
        for line in lines[1:]:
            if not line.strip():
                good += len(line) + 1
                continue
            try:
                row = json.loads(line)
                key = (row["agent"], row["label"])
            except (ValueError, KeyError, TypeError):
                break  # a line cut by a kill: it and anything after it run again
            self.done[key] = row
            good += len(line) + 1
        if good < len(raw):
            with open(self.path, "r+b") as f:
                f.truncate(min(good, len(raw)))

    def append(self, row: dict) -> None:
        """Append one finished row and flush it to disk (a full disk: one line, no partial row)."""
        data = (json.dumps(_plain(row)) + "\n").encode()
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


def suite_header(cfg, quick: bool) -> dict:
    """The journal header of a suite and ``--quick``."""
    return {"suite": dataclasses.asdict(cfg), "quick": bool(quick)}
