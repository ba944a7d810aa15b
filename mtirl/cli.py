"""The ``mtirl`` command line: thin, it parses and delegates."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from mtirl import registry
from mtirl.config import describe_rows, parse_set_options
from mtirl.errors import MtirlError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="mtirl: multitask inverse reinforcement learning benchmarks.")
console = Console()
err_console = Console(stderr=True)


def _fail(exc: Exception) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
    return typer.Exit(2)


@app.command("list")
def list_plugins() -> None:
    """List registered algorithms and suites (a plugin that fails to import shows its error)."""
    try:
        statuses = registry.status_all()
    except MtirlError as exc:
        raise _fail(exc) from None
    table = Table("kind", "name", "from", "status", "description")
    for s in statuses:
        table.add_row(s.entry.kind, s.entry.name, s.entry.distribution,
                      "[green]ok[/]" if s.ok else "[red]broken[/]",
                      s.doc if s.ok else f"[red]{s.error}[/]")
    console.print(table)


@app.command()
def describe(name: Annotated[str, typer.Argument(help="an algorithm or suite name, or 'run'")]) -> None:
    """Print the config fields of an algorithm or suite: key, type, default and doc."""
    from mtirl.runner import RunConfig

    try:
        if name == "run":
            cls, title, doc = RunConfig, "run (keys are set as run.<key>)", RunConfig.__doc__
        elif name in registry.entries("algorithm"):
            obj = registry.load_algorithm(name)
            cls, title, doc = obj.Config, f"algorithm {name}", obj.__doc__
        elif name in registry.entries("suite"):
            obj = registry.load_suite(name)
            cls, title, doc = obj.Config, f"suite {name} (keys are set as suite.<key>)", obj.__doc__
        else:
            registry.load_algorithm(name)  # raises with suggestions
            return
    except MtirlError as exc:
        raise _fail(exc) from None
    table = Table("key", "type", "default", "doc", title=title, title_justify="left")
    for row in describe_rows(cls):
        table.add_row(*row)
    console.print((doc or "").strip().splitlines()[0] if doc else "")
    console.print(table)


@app.command()
def demos(
    suite: Annotated[str, typer.Option(help="suite name")] = "grid2",
    set_: Annotated[list[str] | None, typer.Option("--set", help="run.demos=N, suite.key=value ...")] = None,
) -> None:
    """Generate (or find) the cached expert demonstrations a run of this suite will use."""
    from mtirl.demos import get_demos
    from mtirl.runner import resolve

    try:
        spec = resolve("sgail" if "sgail" in registry.entries("algorithm") else
                       next(iter(registry.entries("algorithm"))), suite, 0,
                       {k: v for k, v in parse_set_options(set_ or []).items()
                        if k.startswith(("run.", "suite."))})
        suite_obj = registry.load_suite(suite)(spec.suite_config)
        trajs, path = get_demos(suite_obj, spec.run.demos, spec.run.demo_seed, spec.run.terminal)
    except MtirlError as exc:
        raise _fail(exc) from None
    table = Table("task", "episodes", "successes", "mean length")
    for t in suite_obj.spec.tasks:
        m = trajs.task == t.index
        table.add_row(t.name, str(int(m.sum())), str(int(trajs.success[m].sum())),
                      f"{trajs.length[m].float().mean().item():.2f}")
    console.print(table)
    console.print(f"demonstrations: {path}", soft_wrap=True)


@app.command()
def run(
    algo: Annotated[str, typer.Option(help="algorithm name (see `mtirl list`)")] = "sgail",
    suite: Annotated[str, typer.Option(help="suite name")] = "grid2",
    seed: Annotated[int, typer.Option(help="run seed")] = 0,
    iterations: Annotated[int | None, typer.Option(help="training iterations")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="override a config value: key=value (algorithm), run.key=value, suite.key=value")] = None,
    out: Annotated[Path, typer.Option(help="output root")] = Path("runs"),
    force: Annotated[bool, typer.Option(help="replace an existing run in the output folder")] = False,
) -> None:
    """Train one algorithm on one suite, with a live progress bar; writes metrics and a recording."""
    from mtirl.runner import execute, resolve, run_dir

    try:
        spec = resolve(algo, suite, seed, parse_set_options(set_ or []), iterations)
        path = run_dir(out, spec)
        names = [t.name for t in registry.load_suite(suite)(spec.suite_config).spec.tasks]
    except MtirlError as exc:
        raise _fail(exc) from None

    latest: dict[str, Any] = {}
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[status]}"), TimeElapsedColumn(), TextColumn("eta"),
               TimeRemainingColumn()]
    with Progress(*columns, console=console, transient=False) as progress:
        bar = progress.add_task(f"{algo} on {suite} seed {seed}", total=spec.run.iterations, status="")

        def on_iteration(it: int, row: dict[str, Any]) -> None:
            if f"eval/{names[0]}/success" in row:
                latest.update(row)
            status = "  ".join(
                f"{n} {round(latest[f'eval/{n}/success'] * spec.run.eval_trials)}/{spec.run.eval_trials}"
                for n in names if f"eval/{n}/success" in latest)
            progress.update(bar, completed=it + 1, status=status)

        try:
            summary = execute(spec, out, force=force, progress=on_iteration)
        except MtirlError as exc:
            raise _fail(exc) from None
        except FloatingPointError as exc:
            raise _fail(f"numerical fault: {exc}") from None
        except KeyboardInterrupt:
            err_console.print(f"interrupted; partial results in {path}")
            raise typer.Exit(130) from None

    trials = summary["eval_trials"]
    table = Table("task", "greedy", "sampled", "all starts", "true return", title="final evaluation",
                  title_justify="left")
    for n in names:
        f = summary["final"][n]
        table.add_row(n, f"{round(f['success'] * trials)}/{trials}",
                      f"{round(f['success_sampled'] * trials)}/{trials}",
                      f"{f['success_all_starts']:.1%}" if "success_all_starts" in f else "-",
                      f"{f['return']:.2f}")
    console.print(table)
    fb = summary["first_bar"]
    if fb:
        console.print(f"every task first reached {summary['success_bar']:.1%} at iteration "
                      f"{fb['iteration']} ({fb['env_steps']:,} env steps, {fb['wall_time']:.1f} s)")
        held = summary.get("bar_held")
        if held:
            console.print(f"and held it for {summary['bar_hold']} evaluations in a row from iteration "
                          f"{held['iteration']} ({held['env_steps']:,} env steps, {held['wall_time']:.1f} s)")
    else:
        console.print(f"the {summary['success_bar']:.1%} bar was not reached on every task")
    console.print(f"{summary['env_steps']:,} env steps in {summary['wall_time']:.1f} s")
    console.print(f"run folder: {path}", soft_wrap=True)
    console.print(f"open the recording with: [bold]rerun {path / 'recording.rrd'}[/]", soft_wrap=True)


def main() -> None:
    try:
        app()
    except MtirlError as exc:  # anything a command did not catch itself
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False)
        sys.exit(2)


if __name__ == "__main__":
    main()
