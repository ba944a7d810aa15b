"""Many runs: variant x suite x seed, one process and one folder per cell.

An :class:`Executor` runs the cells: :class:`LocalPool` (the default) in a process pool on this
machine, :class:`RayExecutor` as Ray tasks on a cluster (``mtirl[ray]``; docs/RAY.md). Both give
the same outcomes, folders and ``matrix.json``.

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
import re
import secrets
import signal
import tempfile
import tomllib
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from mtirl.errors import ConfigError, MtirlError, UnsupportedError
from mtirl.lock import LOCK_NAME, RunLock, RunLockedError
from mtirl.signals import StopFlag

STATUSES = ("complete", "skipped", "failed", "busy", "differs", "interrupted", "unsupported")
"""What :func:`run_cell` reports: ``busy`` = another process holds the cell's folder;
``differs`` = the folder holds a run of another configuration, left alone (``--force``
replaces it); ``interrupted`` = a signal stopped the cell at an iteration boundary, with its
checkpoint written (the same command resumes it)."""

_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+=-]*")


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
    force: bool = False
    """Replace a run of another configuration in the cell's folder (``mtirl matrix --force``)."""

    @property
    def label(self) -> str:
        return f"{self.suite}/{self.variant.name}/seed{self.seed}"


MAX_SEEDS = 10_000
"""The most seeds one matrix takes (a range beyond it is a typo, not an experiment)."""
MAX_SEED = 2**32 - 1
"""The largest seed (the runner's own limit, :data:`mtirl.runner.MAX_SEED`)."""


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
        if b > MAX_SEED or len(seeds) + b - a + 1 > MAX_SEEDS:
            raise ConfigError(f"seeds {text!r}: at most {MAX_SEEDS:,} seeds, each at most "
                              f"{MAX_SEED:,}")
        seeds += range(a, b + 1)
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds {text!r} lists a seed twice")
    return seeds


def _known_keys(path: Path, where: str, table: Mapping[str, Any], known: tuple[str, ...]) -> None:
    """Refuse a key the matrix file does not read (a typo would otherwise run another matrix)."""
    import difflib

    for key in table:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f" (known: {', '.join(known)})"
            raise ConfigError(f"matrix file {path}: {where} has an unknown key {key!r}{hint}")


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
    if not isinstance(head, Mapping):
        raise ConfigError(f"matrix file {path}: 'matrix' must be a table ([matrix])")
    _known_keys(path, "[matrix]", head, ("suites", "seeds", "set"))
    tables = data.get("variants", {})
    if not isinstance(tables, Mapping):
        raise ConfigError(f"matrix file {path}: 'variants' must be tables, [variants.NAME] with "
                          "algo = ...")
    variants = []
    for name, body in tables.items():
        if not isinstance(body, Mapping):
            raise ConfigError(f"matrix file {path}: variant {name!r} must be a table "
                              f"([variants.{name}] with algo = ...)")
        if "algo" not in body:
            nested = [k for k, v in body.items() if isinstance(v, dict)]
            hint = (f" (a dot in a TOML key nests tables: quote the name, "
                    f'[variants."{name}.{nested[0]}"])' if nested else "")
            raise ConfigError(f"matrix file {path}: variant {name!r} has no 'algo'{hint}")
        _known_keys(path, f"variant {name!r}", body, ("algo", "set"))
        variants.append(Variant(name, str(body["algo"]), _strings(body.get("set", {}), name)))
    suites = head.get("suites")
    if isinstance(suites, str):  # suites = "grid2" or "grid2,reacher2"
        suites = [s.strip() for s in suites.split(",") if s.strip()]
    elif suites is not None and (not isinstance(suites, list)
                                 or not all(isinstance(s, str) for s in suites)):
        raise ConfigError(f"matrix file {path}: suites must be a list of names, "
                          f"suites = [\"grid2\"], not {suites!r}")
    seeds = head.get("seeds")
    return variants, suites, None if seeds is None else str(seeds), _strings(head.get("set", {}), "matrix")


def check_name(name: str, what: str = "variant name") -> str:
    """A name that becomes a folder of the matrix: one path component of letters, digits and
    ``. _ + = -``, not starting with a dot or a dash (so never ``..``, ``/abs`` or hidden)."""
    if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name):
        raise ConfigError(f"{what} {name!r} is not a safe folder name: use letters, digits and "
                          ". _ + = - only, starting with a letter or digit")
    return name


MAX_DEMOS = 100_000
"""The most demonstrations per task one cell asks for (beyond it is a typo)."""


def parse_demo_counts(text: str) -> list[int]:
    """``1,4,30`` -> [1, 4, 30]: demonstrations per task, each a positive integer, none twice."""
    counts: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part.isdigit() or not 1 <= int(part) <= MAX_DEMOS:
            raise ConfigError(f"--demos takes a comma list of counts from 1 to {MAX_DEMOS:,}, "
                              f"got {part!r} in {text!r}")
        counts.append(int(part))
    if len(set(counts)) != len(counts):
        raise ConfigError(f"--demos repeats a count: {text!r}")
    return counts


def demo_variants(variants: list[Variant], counts: list[int]) -> list[Variant]:
    """Every variant once per demonstration count, named ``<name>-demos<N>`` with
    ``run.demos=N`` after its own overrides (the axis wins over a variant's run.demos)."""
    return [Variant(f"{v.name}-demos{n}", v.algo, {**v.overrides, "run.demos": str(n)})
            for v in variants for n in counts]


def cells_of(variants: list[Variant], suites: list[str], seeds: list[int],
             common: Mapping[str, str], *, force: bool = False) -> list[Cell]:
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise ConfigError(f"variant names repeat: {names}")
    for v in variants:
        check_name(v.name)
    for s in suites:
        check_name(s, "suite name")
    return [Cell(v, s, k, {**common, **v.overrides}, force) for s in suites for v in variants
            for k in seeds]


def cell_dir(out: Path, cell: Cell) -> Path:
    return out / cell.suite / cell.variant.name / f"seed{cell.seed}"


def is_complete(path: Path, resolved: dict[str, Any]) -> bool:
    from mtirl.runner import stored_config

    try:
        summary = json.loads((path / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return summary.get("status") == "complete" and stored_config(path) == resolved


_MISSING = object()


def config_differences(stored: Mapping[str, Any], resolved: Mapping[str, Any],
                       prefix: str = "") -> list[str]:
    """The dotted keys where two resolved configs differ, each as ``key: stored -> resolved``
    (``(absent)`` where one side lacks the key, as a run made before a setting existed does)."""
    out: list[str] = []
    for key in sorted(set(stored) | set(resolved)):
        a, b = stored.get(key, _MISSING), resolved.get(key, _MISSING)
        name = f"{prefix}{key}"
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out.extend(config_differences(a, b, f"{name}."))
        elif a != b:
            shown = ["(absent)" if v is _MISSING else json.dumps(v) for v in (a, b)]
            out.append(f"{name}: {shown[0]} -> {shown[1]}")
    return out


def run_cell(cell: Cell, out: Path) -> dict[str, Any]:
    """Run one cell (in a worker process); returns its outcome, never raises.

    The outcome's ``status`` is one of :data:`STATUSES`. A ``busy`` cell is being written by
    another process (another matrix invocation on this folder, or an ``mtirl run``): it is left
    alone, its folder untouched, and the outcome's ``note`` says who holds it."""
    from mtirl.runner import Interrupted, execute, stored_config

    path = cell_dir(out, cell)
    if _WORKER_STOP["signum"] is not None:  # the matrix is stopping: start nothing new
        return {"cell": cell.label, "status": "interrupted", "signum": _WORKER_STOP["signum"],
                "note": "not started: the matrix was stopping"}
    try:
        spec = _spec(cell)
        if is_complete(path, spec.resolved()):
            (path / "error.txt").unlink(missing_ok=True)  # an earlier failure's, now outdated
            return {"cell": cell.label, "status": "skipped"}
        stored = stored_config(path)
        # An unfinished cell of the same config resumes from its checkpoint. A folder without a
        # config also goes by resume: should another invocation write and finish this cell
        # before execute takes the lock, execute then finds it done instead of running it again.
        fresh_or_same = stored is None or stored == spec.resolved()
        if not fresh_or_same and not cell.force:
            keys = config_differences(stored, spec.resolved())
            shown = "; ".join(keys[:3]) + (f"; {len(keys) - 3} more" if len(keys) > 3 else "")
            return {"cell": cell.label, "status": "differs",
                    "note": f"{path} holds a run of another configuration ({shown}); left alone "
                            "(--force replaces it)"}
        summary = execute(spec, out, resume=fresh_or_same, force=not fresh_or_same)
        (path / "error.txt").unlink(missing_ok=True)  # an earlier failure's, now outdated
        return {"cell": cell.label, "status": "complete", "summary": summary}
    except RunLockedError as exc:
        return _busy(cell, exc)
    except UnsupportedError as exc:  # refused before its folder is touched: nothing to record
        return {"cell": cell.label, "status": "unsupported", "note": str(exc)}
    except Interrupted as exc:  # checkpointed at an iteration boundary: a re-run resumes it
        return {"cell": cell.label, "status": "interrupted", "signum": exc.signum,
                "note": f"stopped by {exc}, checkpoint written"}
    except Exception as exc:  # a cell's failure must not stop the matrix
        return _failed(cell, path, exc)


def _spec(cell: Cell) -> Any:
    from mtirl.runner import resolve

    return resolve(cell.variant.algo, cell.suite, cell.seed, cell.overrides).with_label(cell.variant.name)


def _busy(cell: Cell, exc: RunLockedError) -> dict[str, Any]:
    return {"cell": cell.label, "status": "busy", "note": f"running elsewhere: {exc}"}


def _failed(cell: Cell, path: Path, exc: Exception) -> dict[str, Any]:
    """Record `exc` (being handled) in the cell's ``error.txt``; the outcome of a failed cell."""
    path.mkdir(parents=True, exist_ok=True)
    message = f"{type(exc).__name__}: {exc}"
    (path / "error.txt").write_text(message + "\n\n" + traceback.format_exc())
    return {"cell": cell.label, "status": "failed", "error": message}


Callback = Callable[[str, Cell, dict[str, Any] | None], None]
"""``on_event(kind, cell, outcome)``: kind ``start`` (outcome None) when a cell is handed to a
worker, then one of :data:`STATUSES` with the cell's outcome."""


class Executor(Protocol):
    """Where and how the cells of a matrix run. Every executor gives each cell the outcome
    :func:`run_cell` would give it and leaves the same files in its folder under `out`."""

    description: str
    """A few words for the live view (``4 jobs``, ``ray at head:6379``)."""

    def run(self, cells: list[Cell], out: Path,
            on_event: Callback | None = None) -> list[dict[str, Any]]:
        """Run every cell; one outcome per cell, in the order they finished."""
        ...


def _emitter(on_event: Callback | None) -> Callback:
    def emit(kind: str, cell: Cell, result: dict[str, Any] | None = None) -> None:
        if on_event is not None:
            on_event(kind, cell, result)

    return emit


class LocalPool:
    """The cells in a pool of `jobs` fresh processes on this machine (1 = in this process, in
    order)."""

    def __init__(self, jobs: int) -> None:
        if jobs < 1:
            raise ConfigError(f"--jobs must be >= 1, got {jobs}")
        self.jobs = jobs
        self.description = f"{jobs} jobs"

    def run(self, cells: list[Cell], out: Path,
            on_event: Callback | None = None) -> list[dict[str, Any]]:
        out.mkdir(parents=True, exist_ok=True)
        results: list[dict[str, Any]] = []
        emit = _emitter(on_event)
        with StopFlag() as stop:
            if self.jobs <= 1:
                for i, cell in enumerate(cells):
                    if stop.signum is not None:
                        raise MatrixInterrupted(results, len(cells) - i, stop.signum)
                    emit("start", cell)
                    result = run_cell(cell, out)  # the cell's own run takes the signals meanwhile
                    results.append(result)
                    emit(result["status"], cell, result)
                    if result["status"] == "interrupted":
                        raise MatrixInterrupted(results, len(cells) - i - 1, result["signum"])
                return results
            return self._pool(cells, out, emit, stop, results)

    def _pool(self, cells: list[Cell], out: Path, emit: Callback, stop: StopFlag,
              results: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The cells in worker processes. On SIGINT or SIGTERM the matrix starts no new cell,
        sends the workers SIGTERM (each running cell checkpoints at the end of its iteration
        and returns ``interrupted``; an idle worker just notes it), waits for them, shuts the
        pool down and raises :class:`MatrixInterrupted`: no process is left behind. SIGTERM,
        not the signal that came: a Ctrl-C also reaches the workers through the process group,
        and a forwarded SIGINT would be their second one, which interrupts at once."""
        ctx = mp.get_context("spawn")  # no inherited torch threads or RNG state
        # runs side by side share the cores: each gets its part for its threads
        share = str(max(1, default_jobs() // self.jobs))
        with cf.ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx,
                                    initializer=_worker_init, initargs=(share,)) as pool:
            pending: dict[cf.Future, Cell] = {}
            queue = list(cells)
            forwarded = False
            while queue or pending:
                if stop.signum is not None and not forwarded:
                    forwarded = True
                    queue.clear()
                    for fut in [f for f in pending if f.cancel()]:
                        pending.pop(fut)
                    for proc in list(getattr(pool, "_processes", {}).values()):
                        with contextlib.suppress(OSError):
                            os.kill(proc.pid, signal.SIGTERM)
                while queue and len(pending) < self.jobs:
                    cell = queue.pop(0)
                    pending[pool.submit(run_cell, cell, out)] = cell
                    emit("start", cell)
                if not pending:
                    break
                done, _ = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    cell = pending.pop(fut)
                    try:
                        result = fut.result()
                    except BaseException as exc:  # the worker process itself died
                        result = {"cell": cell.label, "status": "failed",
                                  "error": f"worker died: {exc}"}
                    results.append(result)
                    emit(result["status"], cell, result)
        if stop.signum is not None:
            finished = {r["cell"] for r in results}
            raise MatrixInterrupted(results, sum(c.label not in finished for c in cells),
                                    stop.signum)
        return results


_WORKER_STOP: dict[str, int | None] = {"signum": None}
"""In a worker process: the signal that asked the matrix to stop (None until one came)."""


def _worker_init(cores: str) -> None:
    """A pool worker's set-up: its share of the cores, and SIGINT/SIGTERM noted rather than
    fatal while it waits between cells (a running cell's own handler takes them meanwhile)."""
    _share_cores(cores)

    def note(signum: int, frame: Any) -> None:
        _WORKER_STOP["signum"] = signum

    signal.signal(signal.SIGINT, note)
    signal.signal(signal.SIGTERM, note)


# -- Ray ----------------------------------------------------------------------------------------

def reachable(address: str, timeout: float = 5.0) -> None:
    """Refuse, with one line and within `timeout` seconds, a Ray ``host:port`` that accepts no
    connection (``auto`` and ``ray://`` addresses are left to Ray)."""
    import socket

    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise MtirlError(f"--address {address!r}: expected host:port, auto or ray://host:port")
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout):
            return
    except OSError as exc:
        raise MtirlError(f"could not reach the Ray cluster at {address}: "
                         f"{exc.strerror or exc} (is `ray start --head` running there?)") from None


RAY_MISSING = "--executor ray needs Ray, which is not installed: pip install 'mtirl[ray]'"
_NOT_SHARED = "not-shared"
_MARKER_PREFIX = ".ray-marker-"


class MatrixInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a matrix: the outstanding cells were cancelled (the running
    ones checkpointed); `results` holds the outcomes of the cells that had come back, and
    `exit_code` is 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM)."""

    def __init__(self, results: list[dict[str, Any]], cancelled: int,
                 signum: int = signal.SIGINT) -> None:
        super().__init__(f"{cancelled} cells cancelled")
        self.results, self.cancelled, self.signum = results, cancelled, int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _folder_files(path: Path) -> dict[str, bytes]:
    """The cell folder's own files (config, metrics, timing, summary, recordings, checkpoint,
    error.txt), without its lock; sub-folders (a retrain's) stay where they are."""
    if not path.is_dir():
        return {}
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())
            if p.is_file() and not p.is_symlink() and p.name != LOCK_NAME}


def _replace_files(path: Path, files: Mapping[str, bytes], before: set[str]) -> None:
    """Make the folder's own files `files`: each written whole and then moved into place, and
    those of `before` that the run removed deleted."""
    path.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if Path(name).name != name or name in ("", ".", "..", LOCK_NAME):
            raise MtirlError(f"a Ray worker returned a bad file name {name!r} for {path}")
        tmp = path / f".{name}.{os.getpid()}.tmp"
        tmp.write_bytes(data)
        os.replace(tmp, path / name)
    for name in before - set(files):
        (path / name).unlink(missing_ok=True)


def _relocate(summary: dict[str, Any], path: Path) -> dict[str, Any]:
    """A summary written in a worker's temporary folder, pointing at the driver's folder."""
    if "run_dir" in summary:
        summary = {**summary, "run_dir": str(path), "recording": str(path / "recording.rrd")}
    return summary


def ray_cell(cell: Cell, out: str, marker: tuple[str, str] | None,
             files: Mapping[str, bytes] | None) -> dict[str, Any]:
    """One cell as a Ray task, on whichever node Ray chose.

    With `marker` (file name, token) the driver hopes that `out` is on a file system this worker
    shares: if the marker file is there with the token, the cell runs in place, exactly as
    :func:`run_cell`; if not, nothing runs and ``{"status": "not-shared"}`` comes back. Without
    it the cell runs in a temporary folder seeded with `files` (the driver's copy of the cell
    folder, so an interrupted cell resumes) and the folder's files come back as bytes."""
    if marker is not None:
        try:
            shared = (Path(out) / marker[0]).read_text() == marker[1]
        except OSError:
            shared = False
        if not shared:
            return {"status": _NOT_SHARED}
        return {"result": run_cell(cell, Path(out))}
    target = cell_dir(Path(out), cell)
    with tempfile.TemporaryDirectory(prefix="mtirl-cell-") as tmp:
        path = cell_dir(Path(tmp), cell)
        path.mkdir(parents=True)
        for name, data in (files or {}).items():
            (path / name).write_bytes(data)
        result = run_cell(cell, Path(tmp))
        if "summary.json" in (back := _folder_files(path)):
            back["summary.json"] = (json.dumps(_relocate(json.loads(back["summary.json"]), target),
                                               indent=2) + "\n").encode()
    if "summary" in result:
        result = {**result, "summary": _relocate(result["summary"], target)}
    return {"result": result, "files": back}


@dataclass
class _InFlight:
    cell: Cell
    cpus: float
    lock: RunLock | None = None
    """Held by the driver while a cell runs away from its folder (copy), so that other
    invocations find it busy."""
    shipped: set[str] = field(default_factory=set)


class RayExecutor:
    """Each cell a Ray task (in a fresh worker process, ``num_cpus`` = `cpus_per_run`, or the
    cell's ``run.threads`` when None) on the cluster at `address` (None: ``$RAY_ADDRESS``, else a
    Ray started on this machine for the matrix), as many at once as the cluster has CPUs.

    Results reach `out` one of two ways (`transfer`): ``auto`` writes a marker file into `out`
    and lets a worker that sees it (a shared file system) write the cell in place; should a
    worker not see it, this and every later cell is sent the ``copy`` way, which runs the cell in
    the worker's temporary folder and returns its files through the object store. In the copy
    way the driver decides skips from its own folder, ships the folder to the worker (an
    interrupted cell resumes there) and holds the folder's lock while the cell is away."""

    def __init__(self, address: str | None = None, cpus_per_run: float | None = None,
                 transfer: str = "auto", grace_s: float = 30.0) -> None:
        try:
            import ray
        except ImportError:
            raise MtirlError(RAY_MISSING) from None
        if cpus_per_run is not None and not cpus_per_run > 0:
            raise ConfigError(f"--cpus-per-run must be > 0, got {cpus_per_run}")
        if transfer not in ("auto", "copy"):
            raise ConfigError(f"--transfer must be auto or copy, got {transfer!r}")
        self._ray = ray
        self.address, self.cpus_per_run, self.transfer = address, cpus_per_run, transfer
        self.grace_s = grace_s
        """How long cancelled runs get to write their checkpoint and summary after Ctrl-C."""
        where = address or os.environ.get("RAY_ADDRESS")
        self.description = f"ray at {where}" if where else "ray on this machine"

    def _connect(self) -> bool:
        """Connect (or start a local Ray); True when this call did, so that run() shuts it."""
        ray = self._ray
        if ray.is_initialized():
            return False
        quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": "WARNING"}
        if self.address is None and not os.environ.get("RAY_ADDRESS"):
            quiet["include_dashboard"] = False  # only for a Ray this call starts
        where = self.address or os.environ.get("RAY_ADDRESS")
        if where:
            reachable(where)  # ray.init waits a long time on an address nothing listens on
        try:
            ray.init(address=self.address, **quiet)
        except Exception as exc:
            where = f"the Ray cluster at {self.address}" if self.address else "Ray"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise MtirlError(f"could not start or reach {where}: {first}") from None
        return True

    def run(self, cells: list[Cell], out: Path,
            on_event: Callback | None = None) -> list[dict[str, Any]]:
        ray = self._ray
        out.mkdir(parents=True, exist_ok=True)
        out = out.resolve()  # the workers' working folder is not ours
        emit = _emitter(on_event)
        task = ray.remote(max_calls=1, max_retries=0)(ray_cell)  # a fresh process for each cell
        marker: tuple[str, str] | None = None
        if self.transfer == "auto":
            marker = (f"{_MARKER_PREFIX}{secrets.token_hex(8)}", secrets.token_hex(16))
        connected = started = False  # connected on the first cell to run: a rerun may need none
        results: list[dict[str, Any]] = []
        pending: dict[Any, _InFlight] = {}
        queue = list(cells)

        def finish(cell: Cell, result: dict[str, Any]) -> None:
            results.append(result)
            emit(result["status"], cell, result)

        specs: dict[str, Any] = {}

        def spec_of(cell: Cell) -> Any:
            if cell.label not in specs:
                specs[cell.label] = _spec(cell)
            return specs[cell.label]

        def cpus(cell: Cell) -> float:
            if self.cpus_per_run is not None:
                return self.cpus_per_run
            try:
                return spec_of(cell).run.threads
            except Exception:  # submit records the error
                return 1

        def submit(cell: Cell) -> float:
            """Hand `cell` to Ray unless it is done or busy; the CPUs it took."""
            nonlocal connected, started
            path = cell_dir(out, cell)
            emit("start", cell)
            try:
                if is_complete(path, spec_of(cell).resolved()):
                    finish(cell, {"cell": cell.label, "status": "skipped"})
                    return 0
            except Exception as exc:
                finish(cell, _failed(cell, path, exc))
                return 0
            if not connected:
                started, connected = self._connect(), True
            job = _InFlight(cell, cpus(cell))
            files = None
            if marker is None:
                job.lock = RunLock(path)
                try:
                    job.lock.acquire()
                except RunLockedError as exc:
                    finish(cell, _busy(cell, exc))
                    return 0
                files = _folder_files(path)
                job.shipped = set(files)
            pending[task.options(num_cpus=job.cpus).remote(cell, str(out), marker, files)] = job
            return job.cpus

        def collect(ref: Any) -> None:
            nonlocal marker
            job = pending.pop(ref)
            path = cell_dir(out, job.cell)
            try:
                reply = ray.get(ref)
                if reply.get("status") == _NOT_SHARED:
                    if marker is not None:
                        (out / marker[0]).unlink(missing_ok=True)
                        marker = None
                    queue.insert(0, job.cell)
                    return
                if "files" in reply:
                    _replace_files(path, reply["files"], job.shipped)
                result = reply["result"]
            except Exception as exc:  # the task itself failed: the worker died, mtirl missing
                text = str(exc).strip().splitlines()
                result = {"cell": job.cell.label, "status": "failed",
                          "error": f"ray task failed: {text[-1] if text else type(exc).__name__}"}
            finally:
                if job.lock is not None:
                    job.lock.release()
            finish(job.cell, result)

        try:
            if marker is not None:
                (out / marker[0]).write_text(marker[1])
            while queue or pending:
                # no more in flight than the cluster has CPUs for: "start" then means running
                free = (ray.cluster_resources().get("CPU", 0.0) if connected else 0.0) \
                    - sum(j.cpus for j in pending.values())
                while queue and (not pending or free >= cpus(queue[0])):
                    free -= submit(queue.pop(0))
                if not pending:
                    continue
                done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                for ref in done:
                    collect(ref)
        except KeyboardInterrupt:
            cancelled = len(pending) + len(queue)
            for ref in pending:
                ray.cancel(ref)  # a KeyboardInterrupt in the task: the run checkpoints and stops
            if pending:
                ray.wait(list(pending), num_returns=len(pending), timeout=self.grace_s)
            for job in pending.values():
                if job.lock is not None:
                    job.lock.release()
            raise MatrixInterrupted(results, cancelled) from None
        finally:
            if marker is not None:
                (out / marker[0]).unlink(missing_ok=True)
            if started:
                ray.shutdown()
        return results


def run_matrix(cells: list[Cell], out: Path, *, jobs: int | None = None,
               executor: Executor | None = None,
               on_event: Callback | None = None) -> list[dict[str, Any]]:
    """Run every cell with `executor`, by default ``LocalPool(jobs)`` (jobs: one per core)."""
    if executor is not None and jobs is not None:
        raise ConfigError("give jobs or an executor, not both")
    if executor is None:
        executor = LocalPool(jobs if jobs is not None else default_jobs())
    return executor.run(cells, out, on_event)


def _share_cores(cores: str) -> None:
    from mtirl.api import CORES_ENV

    os.environ[CORES_ENV] = cores


def default_jobs() -> int:
    """One job per core the process may use (:func:`mtirl.api.available_cores`)."""
    from mtirl.api import available_cores

    return available_cores()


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
            elif e["status"] == "differs":
                # the folder's own run stands: keep what an earlier invocation recorded of it
                e = previous.get(e["dir"], e)
            elif e["status"] == "busy":
                e = _busy_entry(out, cell, e, previous.get(e["dir"]))
            previous[e["dir"]] = e
        tmp = index_path.with_name(f"matrix.json.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(list(previous.values()), indent=2) + "\n")
        os.replace(tmp, index_path)  # a reader never sees half a file


__all__ = ["STATUSES", "Cell", "Executor", "LocalPool", "MatrixInterrupted", "RayExecutor", "Variant",
           "cells_of", "load_matrix_file", "parse_seeds", "run_matrix", "write_index"]
