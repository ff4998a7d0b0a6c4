"""The on-disk record of a sweep: each finished row appended and flushed, the sweep's definition beside it.

A sweep writing to ``out`` keeps two files: ``out`` (CSV, or JSON lines when the name ends in
``.jsonl``) gets one line per finished case, in completion order, flushed at once -- a killed
sweep loses only the cases in flight; ``out + '.sweep.json'`` holds what defines the sweep
(method, base, preset, options, every case's parameters).  Resuming reads both, refuses a
record written by a different definition (naming what differs), keeps the finished rows and
returns the missing cases.  When every case is done the file is rewritten in case order.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from typing import Any

SIDECAR_SUFFIX = ".sweep.json"
_FORMAT = "scp_planner.sweep/1"
_INT = re.compile(r"^[+-]?\d+$")


def record_format(path: str) -> str:
    """``'jsonl'`` for a ``.jsonl`` / ``.ndjson`` name, ``'csv'`` otherwise."""
    return "jsonl" if str(path).lower().endswith((".jsonl", ".ndjson")) else "csv"


def sidecar_path(path: str) -> str:
    return f"{path}{SIDECAR_SUFFIX}"


def jsonable(x: Any) -> Any:
    """``x`` as plain JSON values (arrays as lists, dataclasses as dicts, non-finite floats as text)."""
    import dataclasses

    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, int):
        return int(x)
    if isinstance(x, float):
        return float(x) if math.isfinite(x) else repr(float(x))
    if hasattr(x, "tolist") and callable(x.tolist):  # numpy arrays and scalars
        return jsonable(x.tolist())
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {"type": type(x).__name__, **{f.name: jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}}
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if callable(x) and hasattr(x, "__qualname__"):  # a function: by name (its repr holds an address)
        return f"{getattr(x, '__module__', '?')}.{x.__qualname__}"
    return repr(x)


def definition_diff(old: Mapping[str, Any], new: Mapping[str, Any], limit: int = 4) -> list[str]:
    """What differs between two sweep definitions, as ``'field: file X, now Y'`` lines."""
    out: list[str] = []

    def walk(a: Any, b: Any, where: str) -> None:
        if len(out) >= limit:
            return
        if isinstance(a, dict) and isinstance(b, dict):
            for k in [*a, *[k for k in b if k not in a]]:
                walk(a.get(k, "<unset>"), b.get(k, "<unset>"), f"{where}.{k}" if where else k)
        elif isinstance(a, list) and isinstance(b, list) and where == "cases":
            if len(a) != len(b):
                out.append(f"cases: file has {len(a)}, now {len(b)}")
                return
            for i, (x, y) in enumerate(zip(a, b)):
                walk(x, y, f"cases[{i}]")
        elif a != b:
            out.append(f"{where}: file {_short(a)}, now {_short(b)}")

    walk({k: v for k, v in old.items() if k not in ("format", "version")},
         {k: v for k, v in new.items() if k not in ("format", "version")}, "")
    return out


def _short(v: Any) -> str:
    s = json.dumps(v, sort_keys=True) if not isinstance(v, str) else repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


class SweepRecord:
    """The rows file and its definition sidecar of one sweep (see the module docstring).

    Parameters
    ----------
    path : str
        The rows file.
    definition : dict
        What defines the sweep (plain JSON values); stored in the sidecar, compared on resume.
    columns : dict
        Every column a row may hold, in row order, with its type (``int``, ``float``, ``bool``,
        ``str``); the CSV header, and how CSV cells are read back.
    params : iterable of str
        The grid parameter columns: never an empty string, and a number keeps the int / float it was given as.
    resume : bool
        Keep the finished rows of an existing record of the same definition (else start over).
    """

    def __init__(self, path: str, definition: dict[str, Any], columns: Mapping[str, type], *,
                 params: Iterable[str] = (), resume: bool = False) -> None:
        self.path, self.format = str(path), record_format(path)
        self.definition = {"format": _FORMAT, **definition}
        self.columns = dict(columns)
        self.params = set(params)
        self.rows: list[dict[str, Any]] = []
        self._fh: Any = None
        self._writer: Any = None
        if resume and os.path.exists(self.path):
            self._check_definition()
            self.rows = self._read()
        else:
            self._start()
        self._open_for_append()

    # ---------------------------------------------------------------- start / resume
    def _start(self) -> None:
        tmp = sidecar_path(self.path) + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(_definition_text(self.definition))
        os.replace(tmp, sidecar_path(self.path))
        with open(self.path, "w", encoding="utf-8", newline="") as f:
            if self.format == "csv":
                csv.writer(f).writerow(self.columns)

    def _check_definition(self) -> None:
        side = sidecar_path(self.path)
        try:
            with open(side, encoding="utf-8") as f:
                old = json.load(f)
        except FileNotFoundError:
            raise ValueError(f"resume: {self.path!r} has no sweep record {side!r}, so which sweep wrote it is "
                             "unknown (run without resume to start over, or give another output file)") from None
        except (OSError, ValueError) as exc:
            raise ValueError(f"resume: cannot read {side!r} ({exc})") from None
        if not isinstance(old, dict) or old.get("format") != _FORMAT:
            raise ValueError(f"resume: {side!r} is not a sweep record of this version")
        diff = definition_diff(old, self.definition)
        if diff:
            raise ValueError(f"resume: {self.path!r} was written by a different sweep -- " + "; ".join(diff)
                             + " (run without resume to start over, or give another output file)")

    def _read(self) -> list[dict[str, Any]]:
        """The finished rows; a last line cut short by a kill is removed from the file."""
        with open(self.path, encoding="utf-8", newline="") as f:
            text = f.read()
        if text and not text.endswith("\n"):
            keep = text.rfind("\n") + 1
            text = text[:keep]
            with open(self.path, "r+", encoding="utf-8", newline="") as f:
                f.truncate(len(text.encode("utf-8")))
        if self.format == "jsonl":
            return [self._from_json(json.loads(line)) for line in text.split("\n") if line.strip()]
        if not text:  # killed before the header: write it again
            with open(self.path, "w", encoding="utf-8", newline="") as f:
                csv.writer(f).writerow(self.columns)
            return []
        return [self._from_csv(r) for r in csv.DictReader(io.StringIO(text, newline=""))]

    def _from_json(self, raw: dict[str, Any]) -> dict[str, Any]:
        row = {}
        for k, v in raw.items():
            kind = self.columns.get(k)
            if kind is float and (v is None or isinstance(v, str)):
                v = float("nan") if v is None else float(v)
            row[k] = v
        return row

    def _from_csv(self, raw: Mapping[str, str]) -> dict[str, Any]:
        """A CSV row back as the row it was written from: an empty cell is a missing value (NaN in a
        float column of a solved case), numbers keep int / float as written."""
        failed = raw.get("status") == "error"
        names = [*[c for c in self.columns if c in raw], *[c for c in raw if c not in self.columns]]
        row: dict[str, Any] = {}
        for k in names:
            cell, kind = raw[k], self.columns.get(k, str)
            if cell is None:
                continue
            if cell == "":
                if failed or kind in (int, bool) or k in self.params:
                    continue
                row[k] = float("nan") if kind is float else ""
            elif kind is bool:
                row[k] = cell == "True"
            elif kind is int:
                row[k] = int(cell) if _INT.match(cell) else int(float(cell))
            elif kind is float:
                row[k] = int(cell) if k in self.params and _INT.match(cell) else float(cell)
            else:
                row[k] = cell
        return row

    # ------------------------------------------------------------------- writing
    def _open_for_append(self) -> None:
        self._fh = open(self.path, "a", encoding="utf-8", newline="")
        if self.format == "csv":
            self._writer = csv.DictWriter(self._fh, fieldnames=list(self.columns), extrasaction="ignore")

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one finished row and flush it to the file."""
        try:
            if self.format == "jsonl":
                self._fh.write(_json_line(row))
            else:
                self._writer.writerow({k: _csv_cell(v) for k, v in row.items()})
            self._fh.flush()
        except OSError as exc:
            raise ValueError(f"out: cannot write {self.path!r} ({exc.strerror or exc})") from None

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finish(self, frame: Any, rows: list[dict[str, Any]]) -> None:
        """Every case done: rewrite the file in case order (atomically; the CSV as ``frame.to_csv``)."""
        self.close()
        tmp = f"{self.path}.tmp"
        try:
            if self.format == "csv":
                frame.to_csv(tmp, index=False)
            else:
                with open(tmp, "w", encoding="utf-8") as f:
                    for r in rows:
                        f.write(_json_line(r))
            os.replace(tmp, self.path)
        except OSError as exc:  # the rows stay in the file as they were appended
            raise ValueError(f"out: cannot write {self.path!r} ({exc.strerror or exc})") from None


def _definition_text(d: Mapping[str, Any]) -> str:
    """The sidecar's JSON: one line per field, one per case."""
    parts = []
    for k, v in d.items():
        if k == "cases" and isinstance(v, list):
            body = ",\n".join(f"  {json.dumps(c, sort_keys=True)}" for c in v)
            parts.append(f' "cases": [\n{body}\n ]')
        else:
            parts.append(f" {json.dumps(k)}: {json.dumps(v, sort_keys=True)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def _csv_cell(v: Any) -> Any:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if hasattr(v, "item") and callable(v.item):  # numpy scalars
        v = v.item()
    return v


def _json_line(row: Mapping[str, Any]) -> str:
    d = {k: (None if isinstance(v, float) and math.isnan(v) else jsonable(v)) for k, v in row.items()}
    return json.dumps(d, allow_nan=False) + "\n"


__all__ = ["SIDECAR_SUFFIX", "SweepRecord", "definition_diff", "jsonable", "record_format",
           "sidecar_path"]
