"""The ``mtirl`` command line: thin, it parses and delegates."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import os
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console, Group
from rich.markup import escape
from rich.table import Table

from mtirl import registry
from mtirl.config import describe_rows, parse_set_options
from mtirl.errors import MtirlError, UnknownNameError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="mtirl: multitask inverse reinforcement learning benchmarks.")
console = Console()
err_console = Console(stderr=True)


_PROCESS = {"main": False}
"""Set by :func:`main`: this process is the ``mtirl`` command itself."""

_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO)
"""A full disk, a quota, a file-size limit, the recording's writer stuck: write errors after
which the recording's writer waits for ever."""


def _write_failed(exc: OSError, path: Path) -> typer.Exit:
    """One line for a run that could not write its folder (a full disk, a read-only folder):
    what it keeps; exit code 1.

    On a full disk the process then ends at once (``os._exit``): the Rerun SDK's writer thread
    has failed to write, and both its shutdown at the interpreter's exit and the recording's
    clean-up on garbage collection wait for it for ever. Every file of the run is closed by now
    (written whole or not at all), so nothing is lost by skipping them."""
    kept = ("keeps its last checkpoint (continue with --resume)"
            if (Path(path) / "checkpoint.pt").exists() else "holds no checkpoint")
    out = _os_error(exc, f"; the run folder {path} {kept}", where=path)
    if exc.errno in _FULL and _PROCESS["main"]:  # (not when the app is invoked in-process)
        for stream in (sys.stdout, sys.stderr, console.file, err_console.file):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(1)
    return out


def _check_out_root(out: Path) -> None:
    """--out must be a folder or a path to make one at: not a file, nor under one."""
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                raise MtirlError(f"--out {out}: {p} is a file, not a folder")
            return


def _os_error(exc: OSError, then: str = "", where: Path | None = None) -> typer.Exit:
    """One line for a file the command could not read or write (`then` says what is left):
    exit code 1."""
    name = exc.filename or where
    err_console.print(f"[bold red]error:[/] cannot write{escape(f' {name}' if name else '')}: "
                      f"{escape(exc.strerror or str(exc))}{escape(then)}", highlight=False,
                      soft_wrap=True)
    return typer.Exit(1)


def _fail(exc: Exception) -> typer.Exit:
    # the message is text, not markup: 'mtirl[ray]' must print as written
    err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
    return typer.Exit(2)


@app.command("list")
def list_plugins(
    check: Annotated[bool, typer.Option(
        "--check", help="import every plugin and show which load (slower: imports torch and "
        "each suite's simulator)")] = False,
) -> None:
    """List registered algorithms and suites (with --check, whether each imports)."""
    try:
        statuses = registry.status_all() if check else registry.describe_all()
    except MtirlError as exc:
        raise _fail(exc) from None
    columns = ("kind", "name", "from", "status", "description") if check else (
        "kind", "name", "from", "description")
    table = Table(*columns)
    for s in statuses:
        status = ["[green]ok[/]" if s.ok else "[red]broken[/]"] if check else []
        table.add_row(s.entry.kind, s.entry.name, s.entry.distribution, *status,
                      s.doc if s.ok else f"[red]{escape(s.error)}[/]")
    console.print(table)
    if not check:
        console.print("(read without importing the plugins; `mtirl list --check` imports each "
                      "and shows which load)", style="dim")


@app.command()
def describe(name: Annotated[str, typer.Argument(help="an algorithm or suite name, or 'run'")]) -> None:
    """Print the config fields of an algorithm or suite: key, type, default and doc."""
    from mtirl.settings import RunConfig

    run_defaults: dict[str, object] = {}
    algo_defaults: dict[str, object] = {}
    try:
        if name == "run":
            cls, title, doc = RunConfig, "run (keys are set as run.<key>)", RunConfig.__doc__ or ""
        else:
            kind, found = _described(name)
            cls, doc = found.config, found.doc
            title = f"algorithm {name}" if kind == "algorithm" else \
                f"suite {name} (keys are set as suite.<key>)"
            run_defaults, algo_defaults = found.run_defaults, found.algo_defaults
        rows = describe_rows(cls)
    except MtirlError as exc:
        raise _fail(exc) from None
    table = Table("key", "type", "default", "doc", title=title, title_justify="left")
    for row in rows:
        table.add_row(*row)
    console.print(doc.strip().splitlines()[0] if doc.strip() else "")
    console.print(table)
    if run_defaults:
        console.print("run defaults of this suite: " + ", ".join(
            f"run.{k}={v}" for k, v in run_defaults.items()), soft_wrap=True)
    if algo_defaults:
        console.print("algorithm defaults of this suite (where the algorithm has the key): " +
                      ", ".join(f"{k}={v}" for k, v in algo_defaults.items()), soft_wrap=True)


def _described(name: str) -> tuple[str, registry.Described]:
    """The kind of `name` and what :func:`mtirl.registry.describe` reads of it (each group's
    entry points read once); unknown everywhere: the algorithm group's error, with its
    suggestions."""
    unknown: list[UnknownNameError] = []
    for kind in ("algorithm", "suite"):
        try:
            return kind, registry.describe(kind, name)
        except UnknownNameError as exc:
            unknown.append(exc)
    raise unknown[0]


@app.command()
def demos(
    suite: Annotated[str, typer.Option(help="suite name")] = "grid2",
    set_: Annotated[list[str] | None, typer.Option("--set", help="run.demos=N, suite.key=value ...")] = None,
    export_minari: Annotated[str | None, typer.Option(
        "--export-minari", metavar="ID", help="also write them as the local Minari dataset ID "
        "(namespace/name-v0; needs the minari extra)")] = None,
) -> None:
    """Generate (or find) the cached expert demonstrations a run of this suite will use."""
    from mtirl.demos import get_demos_info, load_demos, validate_demos
    from mtirl.runner import resolve_suite

    try:
        overrides = parse_set_options(set_ or [])
        bad = [k for k in overrides if not k.startswith(("run.", "suite."))]
        if bad:
            raise MtirlError(f"mtirl demos takes run.* and suite.* keys only, got {', '.join(bad)}")
        # the same resolution as `mtirl run`: the suite's run_defaults, then the overrides
        suite_cls, run_cfg, suite_cfg = resolve_suite(
            suite, {k[4:]: v for k, v in overrides.items() if k.startswith("run.")},
            {k[6:]: v for k, v in overrides.items() if k.startswith("suite.")})
        suite_obj = suite_cls(suite_cfg)
        if export_minari is not None and run_cfg.demo_file:
            raise MtirlError("--export-minari writes the suite's own demonstrations; leave "
                             "run.demo_file out")
        from mtirl.minari_io import dataset_id, load_minari

        if (name := dataset_id(run_cfg.demo_file)) is not None:
            path = Path(run_cfg.demo_file)
            trajs = load_minari(name, suite_obj, run_cfg.terminal, run_cfg.demo_tasks)
            validate_demos(trajs, suite_obj, path)
            how = "read from a local Minari dataset (run.demo_file)"
        elif run_cfg.demo_file:
            path = Path(run_cfg.demo_file)
            trajs, _ = load_demos(path)
            validate_demos(trajs, suite_obj, path)
            how = "read from your file (run.demo_file)"
        else:
            trajs, path, generated = get_demos_info(suite_obj, run_cfg.demos, run_cfg.demo_seed,
                                                    run_cfg.terminal)
            how = f"generated now and cached {CACHE_WHERE}" if generated else \
                f"found in the cache {CACHE_WHERE}"
        exported = None
        if export_minari is not None:
            from mtirl.minari_io import datasets_path, export_demos

            dataset = export_minari
            export_demos(suite_obj, dataset, run_cfg.demos, run_cfg.demo_seed, run_cfg.terminal,
                         cached=trajs)
            exported = f"written as the local Minari dataset {dataset} ({datasets_path()})"
    except MtirlError as exc:
        raise _fail(exc) from None
    table = Table("task", "episodes", "successes", "mean length")
    for t in suite_obj.spec.tasks:
        m = trajs.task == t.index
        table.add_row(t.name, str(int(m.sum())), str(int(trajs.success[m].sum())),
                      f"{trajs.length[m].float().mean().item():.2f}")
    console.print(table)
    console.print(f"demonstrations {how}", soft_wrap=True)
    if exported:
        console.print(f"demonstrations {exported}; train on it with --set "
                      f"run.demo_file=minari:{export_minari}", soft_wrap=True, highlight=False)
    # the path stays the last line, alone, so scripts can take it from there
    console.print(f"demonstrations: {path}", soft_wrap=True)


@app.command()
def run(
    algo: Annotated[str, typer.Option(help="algorithm name (see `mtirl list`)")] = "sgail",
    suite: Annotated[str, typer.Option(help="suite name")] = "grid2",
    seed: Annotated[int, typer.Option(help="run seed")] = 0,
    iterations: Annotated[int | None, typer.Option(help="training iterations")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="override a config value: key=value (algorithm), run.key=value, "
        "suite.key=value")] = None,
    out: Annotated[Path, typer.Option(help="output root: the run goes to OUT/<suite>/<name>/seed<N>")]
    = Path("runs"),
    name: Annotated[str | None, typer.Option(
        help="the run's folder name under OUT/<suite>/ (default: the algorithm's name); give runs "
        "with different --set their own")] = None,
    force: Annotated[bool, typer.Option(help="replace an existing run in the output folder")] = False,
    resume: Annotated[bool, typer.Option(help="continue the run in the output folder from its last "
                                         "checkpoint")] = False,
) -> None:
    """Train one algorithm on one suite, with a live progress bar; writes metrics and a recording."""
    from mtirl.runner import Interrupted, execute, resolve, run_dir

    try:
        _check_out_root(out)
        run_spec = resolve(algo, suite, seed, parse_set_options(set_ or []), iterations)
        if name is not None:
            from mtirl.matrix import check_name

            run_spec = run_spec.with_label(check_name(name, "--name"))
        path = run_dir(out, run_spec)
        names = [t.name for t in registry.load_suite(suite)(run_spec.suite_config).spec.tasks]
    except MtirlError as exc:
        raise _fail(exc) from None

    if force and resume:
        raise _fail(MtirlError("--force and --resume exclude each other"))
    trials, total = run_spec.run.eval_trials, run_spec.run.iterations
    latest: dict[str, Any] = {}

    def scores() -> str:
        return task_scores(latest, names, trials)

    display: Any
    if console.is_terminal:
        # (imported here: only a run in a terminal draws a bar, and --help, list and describe
        # start faster without it)
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        columns = [TextColumn("[bold]{task.description}"), BarColumn(bar_width=16),
                   MofNCompleteColumn(), TextColumn("{task.fields[status]}"), TimeElapsedColumn(),
                   TextColumn("eta"), TimeRemainingColumn()]
        display = Progress(*columns, console=console, transient=True)
    else:
        # a transient bar leaves nothing in a redirected log: one plain line per evaluation
        display = contextlib.nullcontext()
    with display:
        bar = None
        if console.is_terminal:
            bar = display.add_task(f"{algo}/{suite}/{seed}", total=total, status="")

        def on_iteration(it: int, row: dict[str, Any]) -> None:
            evaluated = f"eval/{names[0]}/success" in row
            if evaluated:
                latest.update(row)
            if bar is not None:
                display.update(bar, completed=it + 1, status=scores())
            elif evaluated:
                console.print(progress_line(it, total, row, scores()), highlight=False,
                              soft_wrap=True)
                console.file.flush()

        try:
            summary = execute(run_spec, out, force=force, resume=resume, progress=on_iteration)
        except MtirlError as exc:
            raise _fail(exc) from None
        except FloatingPointError as exc:
            kept = (f"the last good checkpoint is kept in {path}"
                    if (path / "checkpoint.pt").exists() else
                    f"no checkpoint was written before it (run folder {path})")
            err_console.print(f"[bold red]error:[/] numerical fault: {exc}; {kept}", soft_wrap=True)
            raise typer.Exit(1) from None
        except OSError as exc:
            raise _write_failed(exc, path) from None
        except Interrupted as exc:
            err_console.print(f"interrupted by {exc}: checkpoint written; continue with "
                              f"--resume (run folder {path})", soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
    print_summary(summary, names, path)


CACHE_WHERE = "($MTIRL_CACHE, default ~/.cache/mtirl)"
CACHE_NOTE = (f"(demonstrations are cached in {CACHE_WHERE[1:-1]}; "
              "--set run.demo_file=PATH uses your own)")


def task_scores(row: dict[str, Any], names: list[str], trials: int) -> str:
    """``bottom_left 12/40  top_right 30/40``: each task's greedy successes in `row`."""
    return "  ".join(f"{n} {round(row[f'eval/{n}/success'] * trials)}/{trials}"
                     for n in names if f"eval/{n}/success" in row)


def progress_line(it: int, total: int, row: dict[str, Any], scores: str) -> str:
    """The plain progress line printed for an evaluation row when stdout is not a terminal.

    `it` is the 0-based iteration, as in metrics.jsonl and the summary's "at iteration N"."""
    return (f"iteration {it}/{total}  env steps {row.get('env_steps', 0):,}  {scores}  "
            f"{row.get('wall_time', 0.0):.1f} s")


def _at_bar(summary: dict[str, Any], name: str) -> bool:
    from mtirl.evaluation import reaches

    return reaches(summary["final"][name]["success"], summary["success_bar"])


def print_reward_table(summary: dict[str, Any], names: list[str]) -> None:
    """The learned reward's primary measures per task, each beside its controls (where the run
    measured them: suites with a table, methods that learn a reward)."""
    from mtirl.report import CONTROLS, METHOD_CONTROLS, PRIMARY

    if not all(f"{m}" in summary["final"][n] for n in names for m in PRIMARY):
        return
    columns = [("learned", "")] + list(METHOD_CONTROLS) + [(f"ctl_{c}", w) for c, w in CONTROLS]
    heads = {"learned": "learned", "wrong_context": "wrong c", "task_blind": "blind",
             "ctl_constant": "-1", "ctl_constant_pos": "+1", "ctl_random": "random",
             "ctl_true": "true", "ctl_other_task": "other"}
    what = {"reward_epic": "EPIC", "reward_dard": "DARD", "reward_vi_success": "VI"}
    table = Table("task", "", *[heads[c] for c, _ in columns], box=None,
                  title="learned reward and its controls (EPIC, DARD: 0 best; VI success on the "
                  "shared dynamics: 1 best)", title_justify="left")
    for n in names:
        f = summary["final"][n]
        for m in PRIMARY:
            cells = [f.get(m if c == "learned" else f"{m}__{c}") for c, _ in columns]
            table.add_row(n if m == PRIMARY[0] else "", what[m],
                          *["-" if v is None else f"{v:.2f}" for v in cells])
    console.print(table)


def print_summary(summary: dict[str, Any], names: list[str], path: Path) -> None:
    """The report printed after `mtirl run`: final evaluation table, the bar, where files went."""
    trials = summary["eval_trials"]
    bar = summary["success_bar"]
    table = Table("task", "greedy", "sampled", "all starts", "true return", "bar",
                  title="final evaluation", title_justify="left")
    for n in names:
        f = summary["final"][n]
        table.add_row(n, f"{round(f['success'] * trials)}/{trials}",
                      f"{round(f['success_sampled'] * trials)}/{trials}",
                      f"{f['success_all_starts']:.1%}" if "success_all_starts" in f else "-",
                      f"{f['return']:.2f}", "ok" if _at_bar(summary, n) else "[red]below[/]")
    console.print(table)
    held_out = summary.get("held_out") or {}
    if held_out:  # tasks never trained on: not part of the bar
        table = Table("held-out task", "greedy", "sampled", "true return",
                      title="held-out tasks (never demonstrated; not part of the bar)",
                      title_justify="left")
        for n, f in held_out.items():
            if "success" in f:
                table.add_row(n, f"{round(f['success'] * trials)}/{trials}",
                              f"{round(f['success_sampled'] * trials)}/{trials}",
                              f"{f['return']:.2f}")
        console.print(table)
    print_reward_table(summary, names)
    fb = summary["first_bar"]
    if fb:
        console.print(f"every task first reached {bar:.1%} at iteration "
                      f"{fb['iteration']} ({fb['env_steps']:,} env steps, {fb['wall_time']:.1f} s)")
        held = summary.get("bar_held")
        if held:
            console.print(f"and held it for {summary['bar_hold']} evaluations in a row from iteration "
                          f"{held['iteration']} ({held['env_steps']:,} env steps, {held['wall_time']:.1f} s)")
        # `is False`: summaries written before the runner recorded final_at_bar say nothing
        if held and summary.get("final_at_bar") is False:
            below = ", ".join(f"{n} {round(summary['final'][n]['success'] * trials)}/{trials}"
                              for n in names if not _at_bar(summary, n))
            console.print(f"[yellow]the run held the bar from iteration {held['iteration']} but its "
                          f"final evaluation fell below it:[/] {below} (bar {bar:.1%})",
                          soft_wrap=True)
    else:
        console.print(f"the {bar:.1%} bar was not reached on every task")
    console.print(f"{summary['env_steps']:,} env steps in {summary['wall_time']:.1f} s")
    console.print(f"run folder: {path}", soft_wrap=True)
    if summary.get("demos"):
        from mtirl.demos import cache_dir

        console.print(f"demonstrations: {summary['demos']}", soft_wrap=True)
        if Path(summary["demos"]).is_relative_to(cache_dir()):
            console.print(CACHE_NOTE, soft_wrap=True)
    from mtirl.review import has_display

    web = "" if has_display() else " --web"
    console.print(f"open the recording with: [bold]mtirl view {path}{web}[/]", soft_wrap=True)


@app.command()
def retrain(
    run_dir: Annotated[Path, typer.Argument(help="a run folder (config.json and checkpoint.pt)")],
    suite: Annotated[str | None, typer.Option(
        help="suite to retrain on (default: the run's); same tasks (or, for a task family, "
        "descriptors of one length) and spaces")] = None,
    iterations: Annotated[int | None, typer.Option(
        help="training iterations (default: the run's)")] = None,
    seed: Annotated[int, typer.Option(help="seed of the fresh generator")] = 0,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="suite.key=value, run.key=value, generator.key=value")] = None,
    out: Annotated[Path | None, typer.Option(
        help="output folder (default: RUN_DIR/retrain/<suite>/seed<k>)")] = None,
    force: Annotated[bool, typer.Option(help="replace a retrain in the output folder")] = False,
) -> None:
    """Freeze a run's learned reward and train a fresh generator on it alone; reports the true
    success per task."""
    from mtirl.retrain import execute_retrain, resolve_retrain
    from mtirl.runner import Interrupted

    try:
        if out is not None:
            _check_out_root(out)
        spec = resolve_retrain(run_dir, suite=suite, overrides=parse_set_options(set_ or []),
                               iterations=iterations, seed=seed, out=out)
    except MtirlError as exc:
        raise _fail(exc) from None
    names = [t.name for t in spec.suite.spec.tasks]
    trials, total = spec.run_spec.run.eval_trials, spec.run_spec.run.iterations
    console.print(f"retraining a fresh generator on the frozen reward of {spec.source.path} "
                  f"({spec.source.run_spec.name}, iteration {spec.source.iteration}) on "
                  f"{spec.run_spec.suite}", soft_wrap=True, highlight=False)

    def on_iteration(it: int, row: dict[str, Any]) -> None:
        if f"eval/{names[0]}/success" in row:
            console.print(progress_line(it, total, row, task_scores(row, names, trials)),
                          highlight=False, soft_wrap=True)

    try:
        summary = execute_retrain(spec, force=force, progress=on_iteration)
    except MtirlError as exc:
        raise _fail(exc) from None
    except FloatingPointError as exc:
        err_console.print(f"[bold red]error:[/] numerical fault: {exc}", soft_wrap=True)
        raise typer.Exit(1) from None
    except OSError as exc:
        raise _write_failed(exc, spec.path) from None
    except Interrupted as exc:
        err_console.print(f"interrupted by {exc} (retrain folder {spec.path})", soft_wrap=True)
        raise typer.Exit(exc.exit_code) from None
    print_summary(summary, names, spec.path)


@app.command()
def matrix(
    algos: Annotated[str | None, typer.Option(
        help="comma-separated algorithms (each its own variant)")] = None,
    suites: Annotated[str | None, typer.Option(help="comma-separated suites")] = None,
    seeds: Annotated[str | None, typer.Option(help="seeds: N, A-B or a comma list")] = None,
    demos: Annotated[str | None, typer.Option(
        help="demonstrations per task as an axis, a comma list (1,4,30): each variant runs with "
        "each count as the variant <name>-demos<N> (run.demos=N)")] = None,
    file: Annotated[Path | None, typer.Option(help="TOML matrix file with named variants")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="override for every cell")] = None,
    iterations: Annotated[int | None, typer.Option(
        help="training iterations of every cell; wins over run.iterations from --set, the file's "
        "set and the variants' set")] = None,
    jobs: Annotated[int | None, typer.Option(
        help="cells run at once, --executor local (default: the number of cores)")] = None,
    out: Annotated[Path, typer.Option(help="matrix folder")] = Path("runs/matrix"),
    executor: Annotated[str, typer.Option(
        help="local: a process pool on this machine; ray: each cell a Ray task (pip install "
        "'mtirl\\[ray]'; docs/RAY.md)")] = "local",
    address: Annotated[str | None, typer.Option(
        help="ray: the cluster's address, host:port or auto (default: $RAY_ADDRESS, else a Ray "
        "started on this machine)")] = None,
    cpus_per_run: Annotated[float | None, typer.Option(
        help="ray: CPUs each cell's task reserves (default: the cell's run.threads)")] = None,
    transfer: Annotated[str | None, typer.Option(
        help="ray: how results reach --out; auto: written in place by workers that share its file "
        "system, else copied; copy: always through Ray's object store")] = None,
    force: Annotated[bool, typer.Option(
        help="replace cells whose folder holds a run of another configuration (without it they "
        "are reported and left alone)")] = False,
) -> None:
    """Run every cell of algorithm (or variant) x suite x seed, skipping finished cells."""
    from rich.live import Live

    from mtirl.matrix import (
        Executor,
        LocalPool,
        MatrixInterrupted,
        RayExecutor,
        Variant,
        cells_of,
        default_jobs,
        demo_variants,
        load_matrix_file,
        parse_demo_counts,
        parse_seeds,
        run_matrix,
        write_index,
    )
    from mtirl.runner import resolve

    try:
        variants: list[Variant] = []
        file_suites, file_seeds, common = None, None, {}
        if file is not None:
            variants, file_suites, file_seeds, common = load_matrix_file(file)
        if algos:
            variants += [Variant(a.strip(), a.strip()) for a in algos.split(",") if a.strip()]
        if not variants:
            raise typer.BadParameter("give --algos or a --file with variants")
        if demos is not None:
            variants = demo_variants(variants, parse_demo_counts(demos))
        suite_list = [s.strip() for s in suites.split(",")] if suites else (file_suites or ["grid2"])
        seed_list = parse_seeds(seeds if seeds is not None else (file_seeds or "0"))
        common = {**common, **parse_set_options(set_ or [])}
        cells = cells_of(variants, suite_list, seed_list, common, force=force)
        if iterations is not None:
            if iterations < 1:
                raise MtirlError(f"--iterations must be >= 1, got {iterations}")
            # applied after the variants' own overrides so that it holds in every cell
            cells = [dataclasses.replace(c, overrides={**c.overrides, "run.iterations": str(iterations)})
                     for c in cells]
        _check_out_root(out)
        for cell in cells:  # refuse bad names and values before anything runs
            resolve(cell.variant.algo, cell.suite, cell.seed, cell.overrides)
        ray_only = [f for f, v in (("--address", address), ("--cpus-per-run", cpus_per_run),
                                   ("--transfer", transfer)) if v is not None]
        pool: Executor
        if executor == "local":
            if ray_only:
                raise MtirlError(f"{', '.join(ray_only)} go with --executor ray")
            pool = LocalPool(jobs if jobs is not None else default_jobs())
        elif executor == "ray":
            if jobs is not None:
                raise MtirlError("--jobs goes with --executor local (Ray runs as many cells at once "
                                 "as the cluster has CPUs for)")
            pool = RayExecutor(address, cpus_per_run, transfer or "auto")
        else:
            raise MtirlError(f"--executor must be local or ray, got {executor!r}")
    except MtirlError as exc:
        raise _fail(exc) from None

    state = {c.label: "queued" for c in cells}
    colours = {"queued": "dim", "running": "yellow", "complete": "green", "skipped": "cyan",
               "busy": "magenta", "differs": "yellow", "unsupported": "dim",
               "failed": "red"}

    def counts_line() -> str:
        counts = {k: sum(v == k for v in state.values()) for k in colours}
        return (f"[bold]{counts['complete'] + counts['skipped']}/{len(cells)} done[/] "
                f"({counts['skipped']} skipped) · [yellow]{counts['running']} running[/] · "
                f"[red]{counts['failed']} failed[/] · "
                + (f"[magenta]{counts['busy']} running elsewhere[/] · " if counts["busy"] else "")
                + (f"{counts['unsupported']} unsupported · " if counts["unsupported"] else "")
                + pool.description)

    def view() -> Group:
        line = counts_line()
        shown = [k for k, v in state.items() if v in ("running", "failed", "busy")][-12:]
        if not shown:
            return Group(line)
        table = Table("cell", "status", box=None)
        for label in shown:
            table.add_row(label, f"[{colours.get(state[label], 'white')}]{state[label]}[/]")
        return Group(line, table)

    # a terminal gets the live view; a log (a pipe, a file) one plain line per finished cell
    live_view = console.is_terminal
    with (Live(view(), console=console, refresh_per_second=4) if live_view
          else contextlib.nullcontext()) as live:
        def on_event(kind: str, cell, result) -> None:
            state[cell.label] = "running" if kind == "start" else kind
            if live_view:
                live.update(view())
            elif kind != "start":
                done = sum(v in ("complete", "skipped", "failed", "busy", "differs", "unsupported")
                           for v in state.values())
                console.print(f"{done}/{len(cells)} {kind} {cell.label}", highlight=False,
                              markup=False, soft_wrap=True)
                console.file.flush()

        stopped = None
        try:
            results = run_matrix(cells, out, executor=pool, on_event=on_event)
        except MatrixInterrupted as stop:
            results, stopped = stop.results, stop
        except MtirlError as exc:  # the executor could not start: no cell has run
            raise _fail(exc) from None
        except OSError as exc:  # the matrix folder itself cannot be made or written
            raise _os_error(exc) from None
    if not live_view:  # the live view's last line, once, for the log
        console.print(counts_line(), highlight=False, soft_wrap=True)
    finished = {r["cell"] for r in results if r["status"] != "interrupted"}
    try:
        write_index(out, [c for c in cells if c.label in {r["cell"] for r in results}], results)
    except OSError as exc:
        raise _os_error(exc) from None
    if stopped is not None or len(finished) < len(cells):
        code = stopped.exit_code if stopped is not None else 130
        err_console.print(f"interrupted: {len(cells) - len(finished)} cells stopped or not "
                          "started (running cells checkpointed), finished cells kept; the same "
                          "command goes on from there", soft_wrap=True)
        raise typer.Exit(code)
    failed = [r for r in results if r["status"] == "failed"]
    for r in failed:
        err_console.print(f"[red]failed[/] {r['cell']}: {r['error']}", soft_wrap=True)
    differs = [r for r in results if r["status"] == "differs"]
    for r in differs:
        err_console.print(f"[yellow]left alone[/] {r['cell']}: {r['note']}", soft_wrap=True)
    for r in results:
        if r["status"] == "unsupported":  # skipped, not failed: the method cannot take the suite
            err_console.print(f"unsupported {r['cell']}: {r['note']}", soft_wrap=True)
    console.print(f"matrix folder: {out}  (tables and curves: mtirl report {out})", soft_wrap=True)
    if failed:
        raise typer.Exit(1)
    if differs:
        raise typer.Exit(2)


@app.command()
def check(
    name: Annotated[str, typer.Argument(help="a registered algorithm, suite or sink")],
    suite: Annotated[str, typer.Option(help="suite to check an algorithm or sink on")] = "grid2",
) -> None:
    """Run the conformance checks on one plugin and print a readable report."""
    from mtirl.testing import check_algorithm, check_sink, check_suite

    try:
        if name in registry.entries("suite"):
            results, what = check_suite(name, raise_on_failure=False), f"suite {name}"
        elif name in registry.entries("sink") and name not in registry.entries("algorithm"):
            results, what = check_sink(name, suite=suite, raise_on_failure=False), f"sink {name}"
        else:
            registry.load_algorithm(name)  # unknown names get suggestions
            results = check_algorithm(name, suite=suite, raise_on_failure=False)
            what = f"algorithm {name} on {suite}"
    except MtirlError as exc:
        raise _fail(exc) from None
    table = Table("", "check", "detail", title=f"conformance: {what}", title_justify="left")
    for c in results:
        table.add_row("[green]pass[/]" if c.ok else "[red]FAIL[/]", c.name, c.detail)
    console.print(table)
    failed = sum(not c.ok for c in results)
    console.print(f"{len(results) - failed} passed, {failed} failed")
    if failed:
        raise typer.Exit(1)


@app.command()
def report(folder: Annotated[Path, typer.Argument(help="a matrix folder")]) -> None:
    """Tables (mean, 95% stratified-bootstrap CI, IQM over seeds) and learning curves."""
    from mtirl.report import make_report

    try:
        paths = make_report(folder)
    except MtirlError as exc:
        raise _fail(exc) from None
    except OSError as exc:
        raise _os_error(exc) from None
    console.print((folder / "table.md").read_text())
    for p in paths:
        console.print(f"wrote {p}", soft_wrap=True)


@app.command()
def view(
    folder: Annotated[Path, typer.Argument(help="a run or matrix folder, or one .rrd file")],
    web: Annotated[bool, typer.Option("--web", help="serve the web viewer for a browser (for "
                                      "machines without a display, or remote ones)")] = False,
    port: Annotated[int, typer.Option(help="gRPC port of the served recordings (--web)")] = 9876,
    web_port: Annotated[int, typer.Option(help="HTTP port of the web viewer (--web)")] = 9090,
    bind: Annotated[str, typer.Option(help="address the web viewer listens on (--web; "
                                      "0.0.0.0 for every interface)")] = "127.0.0.1",
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print the viewer command and "
                                          "exit")] = False,
) -> None:
    """Open every recording under FOLDER in one Rerun viewer (each suite keeps its own layout)."""
    import signal
    import subprocess

    from mtirl.review import check_ports, find_recordings, has_display, viewer_command, web_url

    try:
        paths = find_recordings(folder)
        if web and not dry_run:
            check_ports((port, web_port), bind)
    except MtirlError as exc:
        raise _fail(exc) from None
    command = viewer_command(paths, web=web, port=port, web_port=web_port, bind=bind)
    if dry_run:
        import shlex

        console.print(shlex.join(command), soft_wrap=True, highlight=False, markup=False)
        return
    if not web and not has_display():
        raise _fail(MtirlError("no display here (DISPLAY is not set): use `mtirl view "
                               f"{folder} --web` and open the address it prints in a browser"))
    console.print(f"{len(paths)} recording(s) under {folder}", highlight=False)
    if web:
        console.print(f"open {web_url(port, web_port)} in a browser (Ctrl-C stops); from another "
                      f"machine forward the ports first: ssh -L {web_port}:127.0.0.1:{web_port} "
                      f"-L {port}:127.0.0.1:{port} HOST", soft_wrap=True, highlight=False)
    from mtirl.review import stop

    # its own process group: Ctrl-C or SIGTERM here stop the viewer and the binary its
    # launcher starts (they would otherwise outlive this process)
    viewer = subprocess.Popen(command, start_new_session=True)
    signal.signal(signal.SIGTERM, lambda *_: stop(viewer))
    try:
        code = viewer.wait()
    except KeyboardInterrupt:
        stop(viewer)
        code = 130
    raise typer.Exit(code)


@app.command()
def compare(
    folder: Annotated[Path, typer.Argument(help="a matrix folder (suite/algo/seedN runs)")],
    out: Annotated[Path | None, typer.Option(help="the recording to write "
                                             "(default FOLDER/compare.rrd)")] = None,
    force: Annotated[bool, typer.Option(help="replace an existing --out file")] = False,
) -> None:
    """One recording of a whole matrix: per suite and task, every algorithm's greedy success
    (mean over seeds, band from the worst to the best seed) on one 0-1 axis."""
    from mtirl.review import comparison_table, write_comparison

    try:
        table = comparison_table(folder)
        if out is not None and out.exists() and not force:
            raise MtirlError(f"{out} exists; choose another --out or pass --force to replace it")
        path = write_comparison(folder, out)
    except MtirlError as exc:
        raise _fail(exc) from None
    except OSError as exc:
        raise _os_error(exc) from None
    for suite, tasks in table.items():
        algos = {a: len(s) for t in tasks.values() for a, s in t.items()}
        console.print(f"{suite}: {len(tasks)} tasks; " + ", ".join(
            f"{a} ({n} seeds)" for a, n in algos.items()), highlight=False)
    console.print(f"wrote {path}; open it with: mtirl view {path}", soft_wrap=True, highlight=False)


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"warning: {message}\n"


def _given_value(param: Any, argv: list[str]) -> str | None:
    """The value the command line gave an option (``--iterations abc`` or ``--iterations=abc``)."""
    for opt in getattr(param, "opts", None) or []:
        for i, arg in enumerate(argv):
            if arg == opt and i + 1 < len(argv):
                return argv[i + 1]
            if arg.startswith(opt + "="):
                return arg[len(opt) + 1:]
    return None


def main() -> None:
    _PROCESS["main"] = True
    warnings.formatwarning = _one_line_warning
    try:
        code = app(standalone_mode=False)
    except MtirlError as exc:  # anything a command did not catch itself
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
        sys.exit(2)
    except Exception as exc:
        # the command line itself is wrong (a bad option value, an unknown option): one line,
        # as for every other bad input, instead of the usage box
        message = getattr(exc, "format_message", None)
        if message is None or not hasattr(exc, "exit_code"):
            raise
        command = getattr(getattr(exc, "ctx", None), "command_path", "mtirl")
        text = message()
        given = _given_value(getattr(exc, "param", None), sys.argv[1:])
        if given is not None and repr(given) not in text and f'"{given}"' not in text:
            text += f" (got {given!r})"  # typer >= 0.29's messages leave the value out
        err_console.print(f"[bold red]error:[/] {escape(text)} (see {command} --help)",
                          highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    if isinstance(code, int) and not isinstance(code, bool) and code:
        sys.exit(code)  # a command's typer.Exit(code)


if __name__ == "__main__":
    main()
