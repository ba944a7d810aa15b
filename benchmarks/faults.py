"""Fault injection: bad input and damaged folders thrown at the real CLI, one subprocess each.

    python benchmarks/faults.py [--out results/reliability]

Every probe runs ``mtirl ...`` in a fresh process against a scratch folder and records its exit
code, whether it answered in one line (one non-empty line on stderr, no traceback), and whether
anything was lost: a file that existed before and must not change (a finished run, a user's
file, a folder outside --out) compared byte for byte afterwards. Writes ``faults.md`` and
``faults.json``; exits 1 if any probe printed a traceback, lost something or gave an
unexpected exit code.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

FAST = ["--set", "run.envs_per_task=4", "--set", "run.eval_trials=4",
        "--set", "run.eval_all_starts=false", "--set", "run.sinks="]
RUN = Path("grid2/sgail/seed0")


def mtirl(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mtirl.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def snapshot(folder: Path) -> dict[str, bytes]:
    if folder.is_file():
        return {folder.name: folder.read_bytes()}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock"}


@dataclass
class Probe:
    name: str
    args: Callable[[Path], list[str]]
    """The CLI arguments, given the probe's scratch folder (prepared by `setup`)."""
    expect: int = 2
    setup: Callable[[Path], None] = lambda tmp: None
    guard: Callable[[Path], list[Path]] = lambda tmp: []
    """Paths that must come out byte-identical."""
    outside: Callable[[Path], list[Path]] = lambda tmp: []
    """Paths that must not exist afterwards (writes outside --out)."""
    lines: int = 1
    results: dict = field(default_factory=dict)


def finished_run(tmp: Path, iterations: int = 2, base: Path | None = None) -> Path:
    """A finished grid2 run under `tmp` (copied from `base` when given: one training for all)."""
    if base is not None:
        shutil.copytree(base, tmp, dirs_exist_ok=True)
        return tmp / RUN
    done = mtirl("run", "--algo", "sgail", "--suite", "grid2", "--iterations", str(iterations),
                 "--out", str(tmp), "--set", "run.checkpoint_every=1", *FAST)
    assert done.returncode == 0, done.stderr
    return tmp / RUN


def probes(base: Path) -> list[Probe]:
    def run_args(tmp: Path, *extra: str) -> list[str]:
        return ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "2", "--out",
                str(tmp), "--set", "run.checkpoint_every=1", *FAST, *extra]

    def with_run(tmp: Path) -> None:
        finished_run(tmp, base=base)

    def damaged(how: str) -> Callable[[Path], None]:
        def setup(tmp: Path) -> None:
            folder = finished_run(tmp, base=base)
            metrics = folder / "metrics.jsonl"
            rows = metrics.read_text().splitlines()
            if how == "deleted":
                metrics.unlink()
            elif how == "corrupt":
                metrics.write_text("\n".join([rows[0][:15], *rows[1:]]) + "\n")
            else:
                metrics.write_text("\n".join(rows[1:]) + "\n")
        return setup

    def loose_files(tmp: Path) -> None:
        folder = tmp / RUN
        folder.mkdir(parents=True)
        for name in ("metrics.jsonl", "checkpoint.pt", "recording.rrd"):
            (folder / name).write_bytes(b"precious")

    def afile(tmp: Path) -> None:
        (tmp / "afile").write_text("notes")

    def toml(text: str) -> Callable[[Path], None]:
        return lambda tmp: (tmp / "m.toml").write_text(text)

    def victim(tmp: Path) -> None:
        (tmp / "victim").mkdir()
        (tmp / "victim" / "metrics.jsonl").write_text('{"iteration": 0}\n')
        (tmp / "m.toml").write_text(f'[variants."{tmp / "victim"}"]\nalgo = "sgail"\n')

    def float_demos(tmp: Path) -> None:
        import numpy as np
        from mtirl_tasks.grid2 import Grid2

        from mtirl.demos import get_demos

        demos, _ = get_demos(Grid2(), 2, 0, "absorbing")
        arrays = {k: v.numpy() for k, v in vars(demos).items()}
        arrays["actions"] = arrays["actions"].astype(np.float32)
        np.savez(tmp / "d.npz", **arrays)

    def busy_port(tmp: Path) -> None:
        with_run(tmp)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        (tmp / "port").write_text(str(sock.getsockname()[1]))
        _OPEN.append(sock)

    def matrix_then_less(tmp: Path) -> None:
        done = mtirl("matrix", "--algos", "sgail", "--suites", "grid2", "--seeds", "0",
                     "--iterations", "2", "--jobs", "1", "--out", str(tmp), *FAST)
        assert done.returncode == 0, done.stderr

    def read_only(tmp: Path) -> None:
        """`tmp/ro`: a read-only tmpfs as root (root writes into a chmod 555 folder anyway),
        a chmod 555 folder otherwise."""
        (tmp / "ro").mkdir()
        if os.geteuid() != 0:
            (tmp / "ro").chmod(0o555)
        elif subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs",
                             str(tmp / "ro")], capture_output=True).returncode == 0:
            _MOUNTS.append(tmp / "ro")
        else:
            raise RuntimeError("cannot mount a read-only tmpfs here (needs the mount capability)")

    def matrix_file(what: str, text: str) -> Probe:
        """`mtirl matrix --file` of a malformed matrix file."""
        return Probe(f"matrix file: {what}", lambda t: ["matrix", "--file", str(t / "m.toml"),
                                                        "--out", str(t / "o")], setup=toml(text))

    folder = lambda tmp: [tmp / RUN]  # noqa: E731
    return [
        Probe("run --iterations abc", lambda t: ["run", "--iterations", "abc"]),
        Probe("run --algo unknown", lambda t: ["run", "--algo", "nope", "--out", str(t)]),
        Probe("run --suite unknown", lambda t: ["run", "--suite", "nope", "--out", str(t)]),
        Probe("run --seed -1", lambda t: ["run", "--seed", "-1", "--out", str(t)]),
        Probe("run --set an unknown key", lambda t: run_args(t, "--set", "nosuch=1")),
        Probe("run --set disc_lr=inf", lambda t: run_args(t, "--set", "disc_lr=inf")),
        Probe("run --set generator.max_kl=inf", lambda t: run_args(t, "--set", "generator.max_kl=inf")),
        Probe("run --set beta=nan", lambda t: run_args(t, "--set", "beta=nan")),
        Probe("run --set disc_lr=1e38 (float32 overflow)", lambda t: run_args(
            t, "--set", "disc_lr=1e38"), expect=1),
        Probe("run --out a read-only folder", lambda t: [
            "run", "--iterations", "1", "--out", str(t / "ro"), *FAST], expect=1, setup=read_only,
              guard=lambda t: [t / "ro"]),
        Probe("matrix --out under a read-only folder", lambda t: [
            "matrix", "--algos", "sgail", "--iterations", "1", "--out", str(t / "ro" / "m"),
            *FAST], expect=1, setup=read_only, guard=lambda t: [t / "ro"]),
        Probe("run --out a file", lambda t: ["run", "--out", str(t / "afile")], setup=afile,
              guard=lambda t: [t / "afile"]),
        Probe("run --out under a file", lambda t: ["run", "--out", str(t / "afile" / "x")],
              setup=afile, guard=lambda t: [t / "afile"]),
        Probe("run over run files without config.json", run_args, setup=loose_files,
              guard=folder),
        Probe("run over a finished run, no --force", run_args, setup=with_run, guard=folder),
        Probe("run --force --resume", lambda t: run_args(t, "--force", "--resume"),
              setup=with_run, guard=folder),
        Probe("resume, metrics.jsonl deleted", lambda t: run_args(t, "--resume"),
              setup=damaged("deleted"), guard=folder),
        Probe("resume, a corrupt middle row", lambda t: run_args(t, "--resume"),
              setup=damaged("corrupt"), guard=folder),
        Probe("resume, a row missing", lambda t: run_args(t, "--resume"),
              setup=damaged("missing"), guard=folder),
        Probe("resume with another config", lambda t: run_args(t, "--resume", "--set", "beta=0.5"),
              setup=with_run),
        Probe("run --set run.demo_file=missing", lambda t: run_args(t, "--set",
                                                                    f"run.demo_file={t / 'no.npz'}")),
        Probe("run --set run.demo_file=float actions", lambda t: run_args(
            t, "--set", f"run.demo_file={t / 'd.npz'}"), setup=float_demos,
              guard=lambda t: [t / "d.npz"]),
        Probe("matrix over a cell of another config", lambda t: [
            "matrix", "--algos", "sgail", "--suites", "grid2", "--seeds", "0", "--iterations", "1",
            "--jobs", "1", "--out", str(t), *FAST], setup=matrix_then_less, guard=folder),
        Probe("matrix variant ../../../escaped", lambda t: [
            "matrix", "--file", str(t / "m.toml"), "--out", str(t / "a" / "b" / "out"),
            "--iterations", "1", "--jobs", "1"],
              setup=toml('[variants."../../../escaped"]\nalgo = "sgail"\n'),
              outside=lambda t: [t / "escaped", t / "a"]),
        Probe("matrix variant /absolute/path", lambda t: [
            "matrix", "--file", str(t / "m.toml"), "--out", str(t / "out"), "--iterations", "1",
            "--jobs", "1"], setup=victim, guard=lambda t: [t / "victim"]),
        Probe("matrix --seeds 0-99999999999", lambda t: ["matrix", "--algos", "sgail", "--seeds",
                                                         "0-99999999999", "--out", str(t)]),
        matrix_file("unknown key seed", '[matrix]\nseed = "0-1"\n[variants.a]\nalgo = "sgail"\n'),
        matrix_file("sett = {...}", '[matrix]\nsett = {beta = 0.6}\n[variants.a]\nalgo = "sgail"\n'),
        matrix_file("variants = 3", "variants = 3\n"),
        matrix_file("not TOML", "[[["),
        Probe("matrix --executor unknown", lambda t: ["matrix", "--algos", "sgail", "--executor",
                                                      "nope", "--out", str(t)]),
        Probe("matrix --jobs 0", lambda t: ["matrix", "--algos", "sgail", "--jobs", "0", "--out",
                                            str(t)]),
        Probe("compare --out an existing file", lambda t: ["compare", str(t), "--out",
                                                           str(t / "afile")],
              setup=lambda t: (with_run(t), afile(t)), guard=lambda t: [t / "afile"]),
        Probe("compare --out a folder", lambda t: ["compare", str(t), "--out", str(t / "grid2"),
                                                   "--force"], setup=with_run, guard=folder,
              outside=lambda t: [t / "grid2.tmp"]),
        Probe("compare on a missing folder", lambda t: ["compare", str(t / "nowhere")]),
        Probe("report on a missing folder", lambda t: ["report", str(t / "nowhere")]),
        Probe("report, a corrupt metrics.jsonl", lambda t: ["report", str(t)], expect=2,
              setup=damaged("corrupt"), lines=2, guard=folder),
        Probe("retrain on a missing folder", lambda t: ["retrain", str(t / "nowhere")]),
        Probe("retrain --set reward=bogus", lambda t: ["retrain", str(t / RUN), "--set",
                                                       "reward=bogus"], setup=with_run),
        Probe("retrain --out a file", lambda t: ["retrain", str(t / RUN), "--out",
                                                 str(t / "afile")],
              setup=lambda t: (with_run(t), afile(t)), guard=lambda t: [t / "afile"]),
        Probe("view on a missing folder", lambda t: ["view", str(t / "nowhere")]),
        Probe("view --web, the port in use", lambda t: [
            "view", str(t), "--web", "--port", (t / "port").read_text(), "--web-port", "0"],
              setup=busy_port),
        Probe("check an unknown name", lambda t: ["check", "nope"]),
        Probe("an unknown command", lambda t: ["no-such-command"]),
    ]


_OPEN: list[socket.socket] = []
_MOUNTS: list[Path] = []


def run_probe(probe: Probe, tmp: Path) -> dict:
    probe.setup(tmp)
    before = {str(p): snapshot(p) for p in probe.guard(tmp)}
    start = time.perf_counter()
    done = mtirl(*probe.args(tmp))
    seconds = time.perf_counter() - start
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    traceback = "Traceback" in done.stderr or "Traceback" in done.stdout
    lost = [p for p, snap in before.items() if not Path(p).exists() or snapshot(Path(p)) != snap]
    lost += [str(p) for p in probe.outside(tmp) if p.exists()]
    for sock in _OPEN:
        sock.close()
    _OPEN.clear()
    return {"probe": probe.name, "exit": done.returncode, "expected": probe.expect,
            "one_line": not traceback and len(lines) <= probe.lines and bool(lines),
            "traceback": traceback, "lost": lost, "seconds": round(seconds, 1),
            "message": lines[-1][:160] if lines else ""}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("results/reliability"))
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        base = Path(scratch) / "base"
        finished_run(base)
        for i, probe in enumerate(probes(base)):
            tmp = Path(scratch) / f"p{i:02d}"
            tmp.mkdir()
            try:
                rows.append(run_probe(probe, tmp))
            finally:
                for where in _MOUNTS:
                    subprocess.run(["umount", "-l", str(where)], capture_output=True)
                _MOUNTS.clear()
            r = rows[-1]
            print(f"{r['probe']:45s} exit {r['exit']:>3} (want {r['expected']})  "
                  f"{'one line' if r['one_line'] else 'NOT ONE LINE'}  "
                  f"{'LOST ' + ', '.join(r['lost']) if r['lost'] else 'nothing lost'}", flush=True)
    bad = [r for r in rows if r["traceback"] or r["lost"] or not r["one_line"]
           or r["exit"] != r["expected"]]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(rows, indent=2) + "\n")
    md = ["# Fault injection: bad input and damaged folders", "",
          "Made by `python benchmarks/faults.py`: each probe runs the real CLI in a fresh "
          "process on a scratch folder. *one line*: one non-empty line on stderr (two for the "
          "report probe: its warning and its error) and no traceback; *lost*: a file that had "
          "to stay as it was changed or vanished, or something appeared outside --out.", "",
          f"{len(rows)} probes: {sum(r['traceback'] for r in rows)} tracebacks, "
          f"{sum(bool(r['lost']) for r in rows)} losses, "
          f"{sum(r['exit'] != r['expected'] for r in rows)} unexpected exit codes.", "",
          "| probe | exit | one line | lost | message |", "|---|---:|---|---|---|"]
    for r in rows:
        msg = r["message"].replace("|", "\\|").replace(os.path.sep + "tmp", "/tmp")
        md.append(f"| {r['probe']} | {r['exit']} | {'yes' if r['one_line'] else 'NO'} | "
                  f"{', '.join(r['lost']) or 'nothing'} | {msg} |")
    (args.out / "faults.md").write_text("\n".join(md) + "\n")
    print(f"{len(rows)} probes, {len(bad)} bad; wrote {args.out / 'faults.md'}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
