"""Reviewing many runs at once: open every recording of a folder in one viewer, and one
comparison recording of a whole matrix.

:func:`viewer_command` is what ``mtirl view DIR`` runs: the Rerun viewer on every recording under
DIR (native, or with ``web`` the web viewer served for a browser, which works on a machine without
a display). :func:`write_comparison` is ``mtirl compare DIR``: the greedy success of every
algorithm x seed of the runs under DIR, per suite and task, in one recording whose views put all
algorithms of a task on one 0-1 axis, each algorithm in its own colour, as its mean over seeds
with the band between its worst and best seed (and every seed on a second tab).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from mtirl.errors import MtirlError

ALGO_COLOURS = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189),
                (140, 86, 75), (227, 119, 194), (23, 190, 207))
"""One colour per algorithm of a comparison, in the order the algorithms are listed."""
COMPARISON = "compare.rrd"
UNIT_RANGE = (-0.05, 1.05)
"""The y range of every 0-1 plot (here and in a run's recording, :mod:`mtirl.record`): a
margin, so that a curve at 0 or 1 is not drawn on the edge."""


def find_recordings(folder: Path) -> list[Path]:
    """Every ``.rrd`` under `folder` (a run folder, a matrix folder, or one file), sorted."""
    folder = Path(folder)
    if folder.is_file() and folder.suffix == ".rrd":
        return [folder]
    if not folder.is_dir():
        raise MtirlError(f"{folder} is not a folder or an .rrd file")
    found = sorted(folder.rglob("*.rrd"))
    if not found:
        raise MtirlError(f"no recordings (.rrd) under {folder}")
    return found


def web_url(port: int, web_port: int) -> str:
    """The address that opens the served recordings in a browser."""
    return (f"http://127.0.0.1:{web_port}/?url="
            + quote(f"rerun+http://127.0.0.1:{port}/proxy", safe=""))


def _rerun() -> list[str]:
    exe = shutil.which("rerun", path=os.path.dirname(sys.executable) + os.pathsep
                       + os.environ.get("PATH", ""))
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def has_display() -> bool:
    """Whether a native window can open (always on macOS and Windows)."""
    if sys.platform != "linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(paths: Sequence[Path], *, web: bool, port: int = 9876,
                   web_port: int = 9090, bind: str = "127.0.0.1") -> list[str]:
    """The ``rerun`` command that opens `paths` (natively, or served for a browser on `bind`,
    loopback unless asked otherwise)."""
    files = [str(p) for p in paths]
    if web:
        return [*_rerun(), "--serve-web", "--bind", bind, "--port", str(port),
                "--web-viewer-port", str(web_port), *files]
    return [*_rerun(), *files]


def check_ports(ports: Sequence[int], bind: str = "127.0.0.1") -> None:
    """Refuse, with one line, a port another program is listening on (before anything is
    started or an address printed)."""
    import socket

    for port in ports:
        with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET,
                           socket.SOCK_STREAM) as sock:
            try:
                sock.bind((bind, port))
            except OSError as exc:
                raise MtirlError(f"port {port} on {bind} is in use ({exc.strerror}); choose "
                                 "another with --port / --web-port") from None


def stop(process: Any) -> None:
    """Terminate a viewer started in its own session, with everything it started."""
    import signal

    try:
        os.killpg(process.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        process.wait(10)
    except Exception:
        os.killpg(process.pid, signal.SIGKILL)


# -- comparison -----------------------------------------------------------------------------


def _runs(folder: Path) -> list[dict[str, Any]]:
    """Every run under `folder` with a summary: suite, label, seed, and its greedy evaluations."""
    out = []
    for summary in sorted(Path(folder).rglob("summary.json")):
        try:
            s = json.loads(summary.read_text())
            rows = [json.loads(line) for line in
                    (summary.parent / "metrics.jsonl").read_text().splitlines() if line.strip()]
            suite, label, seed = s["suite"], s.get("label") or s["algo"], int(s["seed"])
        except (OSError, ValueError, KeyError) as exc:
            raise MtirlError(f"{summary.parent}: not a readable run folder ({type(exc).__name__})") from None
        evals = [r for r in rows if any(k.startswith("eval/") and k.endswith("/success") for k in r)]
        if evals:
            out.append({"suite": suite, "label": label, "seed": seed, "evals": evals,
                        "status": s.get("status")})
    return out


def comparison_table(folder: Path) -> dict[str, dict[str, dict[str, dict[int, list[tuple[int, float]]]]]]:
    """suite -> task -> algorithm label -> seed -> [(iteration, greedy success)]."""
    table: dict[str, Any] = {}
    for run in _runs(folder):
        for row in run["evals"]:
            for key, value in row.items():
                parts = key.split("/")
                if len(parts) == 3 and parts[0] == "eval" and parts[2] == "success":
                    (table.setdefault(run["suite"], {}).setdefault(parts[1], {})
                     .setdefault(run["label"], {}).setdefault(run["seed"], [])
                     .append((int(row["iteration"]), float(value))))
    if not table:
        raise MtirlError(f"no evaluated runs under {folder} (looked for */summary.json with "
                         "eval/<task>/success in metrics.jsonl)")
    return table


def _band(series: dict[int, list[tuple[int, float]]]) -> tuple[list[int], np.ndarray]:
    """Iterations every seed evaluated, and the seeds' success there [seeds, iterations]."""
    common = sorted(set.intersection(*[{it for it, _ in s} for s in series.values()]))
    values = np.array([[dict(s)[it] for it in common] for s in series.values()])
    return common, values


def write_comparison(folder: Path, out: Path | None = None) -> Path:
    """Write the comparison recording of the runs under `folder` (default ``folder/compare.rrd``).

    Entities (timeline ``iteration``): ``success/<suite>/<task>/<algo>/{mean,worst,best}`` over
    the seeds at the iterations all seeds evaluated, and ``seeds/<suite>/<task>/<algo>/seed<k>``.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    table = comparison_table(folder)
    out = Path(out) if out is not None else Path(folder) / COMPARISON
    if out.is_dir():
        raise MtirlError(f"{out} is a folder; --out names the recording file to write")
    labels = sorted({a for tasks in table.values() for algos in tasks.values() for a in algos})
    colour = {a: ALGO_COLOURS[i % len(ALGO_COLOURS)] for i, a in enumerate(labels)}
    rec = rr.RecordingStream("mtirl-compare", recording_id=str(uuid.uuid4()))
    tabs: list[Any] = []
    seed_tabs: list[Any] = []
    axis = rrb.ScalarAxis(range=UNIT_RANGE)
    for suite, tasks in sorted(table.items()):
        views, seed_views = [], []
        for task, algos in sorted(tasks.items()):  # the viewer's order (entity paths)
            base = f"success/{suite}/{task}"
            for algo, series in algos.items():
                c = colour[algo]
                pale = tuple(int(0.45 * v + 0.55 * 215) for v in c)
                n = len(series)
                rec.log(f"{base}/{algo}/mean", rr.SeriesLines(colors=[c], widths=[3.0],
                                                               names=[f"{algo} (mean of {n})"]),
                        static=True)
                for edge in ("worst", "best"):
                    rec.log(f"{base}/{algo}/{edge}", rr.SeriesLines(
                        colors=[pale], widths=[1.0], names=[f"{algo} {edge} seed"]), static=True)
                for seed in series:
                    rec.log(f"seeds/{suite}/{task}/{algo}/seed{seed}", rr.SeriesLines(
                        colors=[c], widths=[1.0], names=[f"{algo} seed {seed}"]), static=True)
            for algo, series in algos.items():
                its, values = _band(series)
                for j, it in enumerate(its):
                    rec.set_time("iteration", sequence=it)
                    rec.log(f"{base}/{algo}/mean", rr.Scalars(float(values[:, j].mean())))
                    rec.log(f"{base}/{algo}/worst", rr.Scalars(float(values[:, j].min())))
                    rec.log(f"{base}/{algo}/best", rr.Scalars(float(values[:, j].max())))
                for seed, points in series.items():
                    for it, v in points:
                        rec.set_time("iteration", sequence=it)
                        rec.log(f"seeds/{suite}/{task}/{algo}/seed{seed}", rr.Scalars(v))
            views.append(rrb.TimeSeriesView(origin=f"/{base}", name=f"{suite} {task}: success",
                                            axis_y=axis))
            seed_views.append(rrb.TimeSeriesView(origin=f"/seeds/{suite}/{task}",
                                                 name=f"{suite} {task}: every seed", axis_y=axis))
        tabs.append(rrb.Grid(*views, name=suite))
        seed_tabs.append(rrb.Grid(*seed_views, name=f"{suite}: every seed"))
    legend = "\n".join(f"- {a}: rgb{colour[a]}" for a in labels)
    rec.log("about", rr.TextDocument(
        f"Greedy success per task of every run under {Path(folder).resolve()}: per algorithm the "
        "mean over its seeds (thick) between its worst and best seed (thin, pale), at the "
        f"iterations every seed evaluated.\n\nAlgorithms:\n{legend}",
        media_type=rr.MediaType.MARKDOWN), static=True)
    bp = rrb.Blueprint(rrb.Tabs(*tabs, *seed_tabs, rrb.TextDocumentView(origin="/about",
                                                                        name="about"),
                                active_tab=0), collapse_panels=True)
    tmp = out.with_name(out.name + ".tmp")
    try:
        rec.save(str(tmp), default_blueprint=bp)
        rec.send_recording_name(f"comparison of {Path(folder).name}")
        rec.flush()
        rec.disconnect()
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out
