"""Many runs: variant x suite x seed in a local process pool, one process and one folder per cell.

A variant is a named algorithm configuration (``sgail-erc`` = ``sgail`` with ``beta=0.9``). Cells
already complete with the same resolved config are skipped; a failing cell records its error and
the others go on. Several ``mtirl matrix`` invocations may share one output folder: each cell's
run holds its folder's lock (:mod:`mtirl.lock`), so a cell another invocation is running is
reported ``busy`` (running elsewhere) and left to it, and the invocations share out the cells.

Matrix file (TOML)::

    [matrix]
    suites = ["grid2"]
    seeds = "0-4"
    set = { "run.demos" = "30" }        # applied to every cell

    [variants.sgail]
    algo = "sgail"

    [variants.sgail-erc]
    algo = "sgail"
    set = { beta = "0.9" }
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import fcntl
import json
import multiprocessing as mp
import os
import tomllib
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mtirl.errors import ConfigError
from mtirl.lock import RunLockedError

STATUSES = ("complete", "skipped", "failed", "busy")
"""What :func:`run_cell` reports: ``busy`` = another process holds the cell's folder."""


@dataclass(frozen=True)
class Variant:
    name: str
    algo: str
    overrides: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Cell:
    variant: Variant
    suite: str
    seed: int
    overrides: Mapping[str, str]
    """The matrix-wide overrides followed by the variant's own (the variant's win)."""

    @property
    def label(self) -> str:
        return f"{self.suite}/{self.variant.name}/seed{self.seed}"


def parse_seeds(text: str) -> list[int]:
    """``3`` -> [3]; ``0-4`` -> [0..4]; ``0,2,5`` -> [0, 2, 5]."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        lo, dash, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if dash else a
        except ValueError:
            raise ConfigError(f"seeds {text!r}: expected N, A-B or a comma list of them") from None
        if a < 0 or b < a:
            raise ConfigError(f"seeds {text!r}: the range {part!r} is empty or negative")
        seeds += range(a, b + 1)
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds {text!r} lists a seed twice")
    return seeds


def _strings(table: Mapping[str, Any], where: str) -> dict[str, str]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: 'set' must be a table of key = value")
    return {str(k): str(v).lower() if isinstance(v, bool) else str(v) for k, v in table.items()}


def load_matrix_file(path: Path) -> tuple[list[Variant], list[str] | None, str | None, dict[str, str]]:
    """Variants, suites, seeds and common overrides from a TOML matrix file."""
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"matrix file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"matrix file {path} is not valid TOML: {exc}") from None
    unknown = set(data) - {"matrix", "variants"}
    if unknown:
        raise ConfigError(f"matrix file {path}: unknown tables {sorted(unknown)}")
    head = data.get("matrix", {})
    variants = []
    for name, body in data.get("variants", {}).items():
        if "algo" not in body:
            nested = [k for k, v in body.items() if isinstance(v, dict)]
            hint = (f" (a dot in a TOML key nests tables: quote the name, "
                    f'[variants."{name}.{nested[0]}"])' if nested else "")
            raise ConfigError(f"matrix file {path}: variant {name!r} has no 'algo'{hint}")
        variants.append(Variant(name, str(body["algo"]), _strings(body.get("set", {}), name)))
    suites = head.get("suites")
    seeds = head.get("seeds")
    return variants, suites, None if seeds is None else str(seeds), _strings(head.get("set", {}), "matrix")


def cells_of(variants: list[Variant], suites: list[str], seeds: list[int],
             common: Mapping[str, str]) -> list[Cell]:
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise ConfigError(f"variant names repeat: {names}")
    return [Cell(v, s, k, {**common, **v.overrides}) for s in suites for v in variants for k in seeds]


def cell_dir(out: Path, cell: Cell) -> Path:
    return out / cell.suite / cell.variant.name / f"seed{cell.seed}"


def is_complete(path: Path, resolved: dict[str, Any]) -> bool:
    from mtirl.runner import stored_config

    try:
        summary = json.loads((path / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return summary.get("status") == "complete" and stored_config(path) == resolved


def run_cell(cell: Cell, out: Path) -> dict[str, Any]:
    """Run one cell (in a worker process); returns its outcome, never raises.

    The outcome's ``status`` is one of :data:`STATUSES`. A ``busy`` cell is being written by
    another process (another matrix invocation on this folder, or an ``mtirl run``): it is left
    alone, its folder untouched, and the outcome's ``note`` says who holds it."""
    from mtirl.runner import execute, resolve, stored_config

    path = cell_dir(out, cell)
    try:
        spec = resolve(cell.variant.algo, cell.suite, cell.seed, cell.overrides)
        spec = spec.with_label(cell.variant.name)
        if is_complete(path, spec.resolved()):
            return {"cell": cell.label, "status": "skipped"}
        stored = stored_config(path)
        # An unfinished cell of the same config resumes from its checkpoint. A folder without a
        # config also goes by resume: should another invocation write and finish this cell
        # before execute takes the lock, execute then finds it done instead of running it again.
        fresh_or_same = stored is None or stored == spec.resolved()
        summary = execute(spec, out, resume=fresh_or_same, force=not fresh_or_same)
        return {"cell": cell.label, "status": "complete", "summary": summary}
    except RunLockedError as exc:
        return {"cell": cell.label, "status": "busy", "note": f"running elsewhere: {exc}"}
    except Exception as exc:  # a cell's failure must not stop the matrix
        path.mkdir(parents=True, exist_ok=True)
        message = f"{type(exc).__name__}: {exc}"
        (path / "error.txt").write_text(message + "\n\n" + traceback.format_exc())
        return {"cell": cell.label, "status": "failed", "error": message}


Callback = Callable[[str, Cell, dict[str, Any] | None], None]


def run_matrix(cells: list[Cell], out: Path, *, jobs: int,
               on_event: Callback | None = None) -> list[dict[str, Any]]:
    """Run every cell, `jobs` at a time (jobs = 1 runs them in this process, in order)."""
    out.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []

    def emit(kind: str, cell: Cell, result: dict[str, Any] | None = None) -> None:
        if on_event is not None:
            on_event(kind, cell, result)

    if jobs <= 1:
        for cell in cells:
            emit("start", cell)
            result = run_cell(cell, out)
            results.append(result)
            emit(result["status"], cell, result)
        return results
    ctx = mp.get_context("spawn")  # no inherited torch threads or RNG state
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        pending = {}
        queue = list(cells)
        while queue or pending:
            while queue and len(pending) < jobs:
                cell = queue.pop(0)
                pending[pool.submit(run_cell, cell, out)] = cell
                emit("start", cell)
            done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                cell = pending.pop(fut)
                try:
                    result = fut.result()
                except BaseException as exc:  # the worker process itself died
                    result = {"cell": cell.label, "status": "failed", "error": f"worker died: {exc}"}
                results.append(result)
                emit(result["status"], cell, result)
    return results


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


@contextlib.contextmanager
def _index_lock(out: Path) -> Iterator[None]:
    """Serialise the read-merge-write of matrix.json between invocations sharing `out`."""
    fd = os.open(out / ".matrix.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the flock


def _holder_alive(path: Path) -> bool:
    """Whether the pid in `path`'s lock file is a live process. Read, never locked: taking the
    lock to test it would make a process starting that cell at the same instant find it busy."""
    from mtirl.lock import LOCK_NAME

    try:
        pid = int((path / LOCK_NAME).read_text().strip())
    except (OSError, ValueError):
        return False  # released locks are emptied
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _busy_entry(out: Path, cell: Cell, entry: dict[str, Any],
                previous: dict[str, Any] | None) -> dict[str, Any]:
    """The index entry of a cell this invocation found busy: what its folder shows now."""
    path = cell_dir(out, cell)
    try:
        status = json.loads((path / "summary.json").read_text()).get("status")
    except (OSError, json.JSONDecodeError, AttributeError):
        status = None
    if status == "complete":  # the other process has finished it meanwhile
        return {**entry, "status": "complete", "error": None}
    if _holder_alive(path):
        return {**entry, "status": "busy", "note": "running elsewhere"}
    # the other process has let go without completing it: its own record says how it ended
    if previous is not None and previous.get("status") not in (None, "busy", "unknown"):
        return previous
    return {**entry, "status": status or "unknown"}


def write_index(out: Path, cells: list[Cell], results: list[dict[str, Any]]) -> None:
    """``matrix.json``: every cell, its folder and its outcome (the report reads it).

    Entries of other cells (an earlier or a concurrent invocation's) are kept. A cell this
    invocation found ``busy`` never overwrites another invocation's record of it: it is written
    as the folder shows it now (complete, still ``busy`` with the note "running elsewhere", or the
    other invocation's own entry once that has let go)."""
    by_label = {r["cell"]: r for r in results}
    index = [{"variant": c.variant.name, "algo": c.variant.algo, "suite": c.suite, "seed": c.seed,
              "overrides": dict(c.overrides), "dir": str(cell_dir(out, c).relative_to(out)),
              "status": by_label.get(c.label, {}).get("status", "unknown"),
              "error": by_label.get(c.label, {}).get("error")} for c in cells]
    out.mkdir(parents=True, exist_ok=True)
    index_path = out / "matrix.json"
    with _index_lock(out):
        previous: dict[str, Any] = {}
        if index_path.exists():
            try:
                previous = {e["dir"]: e for e in json.loads(index_path.read_text())}
            except (OSError, json.JSONDecodeError, KeyError, TypeError):
                previous = {}
        for cell, e in zip(cells, index):
            if e["status"] == "skipped":
                e["status"] = "complete"
            elif e["status"] == "busy":
                e = _busy_entry(out, cell, e, previous.get(e["dir"]))
            previous[e["dir"]] = e
        tmp = index_path.with_name(f"matrix.json.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(list(previous.values()), indent=2) + "\n")
        os.replace(tmp, index_path)  # a reader never sees half a file


__all__ = ["STATUSES", "Cell", "Variant", "cells_of", "load_matrix_file", "parse_seeds",
           "run_matrix", "write_index"]
