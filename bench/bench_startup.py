"""Start-up time of the command line (issue 32, item 2): ``rampnet --help``, each command's
``--help`` and, with ``--fly``, a 5 s nominal flight, each in a fresh interpreter, for this
tree and for an earlier commit (``--before REV``, exported with ``git archive``). The runs of
both trees alternate, so a busy machine slows both alike: compare the ratios. Also says which
heavy libraries each tree's ``rampnet --help`` and nominal flight import (``-X importtime``).

    python bench/bench_startup.py --before f787555 [--repeats 5] [--fly] [--all-before]
        [--write docs/performance.md]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from rampnet.benchreport import machine_line, update_section

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "scipy", "casadi", "matplotlib")
COMMANDS = [[], ["fly"], ["collect"], ["train"], ["train", "pinn"], ["train", "knode"],
            ["train", "gp"], ["train", "pinn-id"], ["import"], ["tune-pid"], ["reproduce"],
            ["verify"], ["calibrate"]]
#: the commands also timed on the earlier tree (there every --help built the same parser, so
#: a few stand for all; --all-before times every one)
BEFORE = [[], ["fly"], ["train", "pinn"], ["reproduce"]]


def _export(rev: str, into: Path) -> Path:
    """``src/`` of commit ``rev`` under ``into``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev, "src"],
                             capture_output=True, check=True).stdout
    tar = into / "src.tar"
    tar.write_bytes(archive)
    with tarfile.open(tar) as t:
        t.extractall(into, filter="data")
    return into / "src"


def _run(src: Path, argv: list[str], importtime: bool = False) -> tuple[float, str]:
    """Wall time (s) of ``python -m rampnet.cli ARGV`` on tree ``src``, and its stderr."""
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, *(["-X", "importtime"] if importtime else []), "-m", "rampnet.cli",
           *argv]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} on {src}: exit {res.returncode}: "
                           f"{res.stderr[-2000:]}")
    return wall, res.stderr


def _heavy(stderr: str) -> list[str]:
    """The heavy libraries an ``-X importtime`` log shows imported."""
    names = {line.rsplit("|", 1)[-1].strip() for line in stderr.splitlines()
             if line.startswith("import time:")}
    return [m for m in HEAVY if m in names]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="the earlier commit (git revision)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--fly", action="store_true", help="also time a 5 s nominal flight")
    ap.add_argument("--all-before", action="store_true",
                    help="time every command on the earlier tree (default: a few)")
    ap.add_argument("--write", help="update this markdown file's bench_startup section")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"before": _export(args.before, Path(tmp)), "now": ROOT / "src"}
        jobs = [(" ".join(["rampnet", *c, "--help"]), [*c, "--help"]) for c in COMMANDS]
        both = {" ".join(["rampnet", *c, "--help"]) for c in (COMMANDS if args.all_before
                                                              else BEFORE)}
        if args.fly:
            jobs.append(("rampnet fly (5 s nominal)", ["fly", "--duration", "5", "--out",
                                                       str(Path(tmp) / "fly")]))
            both.add(jobs[-1][0])
        times = {(t, name): [] for t in trees for name, _ in jobs}
        for i in range(args.repeats):  # the trees alternate: the same load on both
            for name, argv in jobs:
                for tree, src in trees.items():
                    if tree == "now" or name in both:
                        times[tree, name].append(_run(src, argv)[0])
            print(f"repeat {i + 1} of {args.repeats} done", file=sys.stderr, flush=True)
        probed = [jobs[0]] + ([jobs[-1]] if args.fly else [])  # --help, and the flight
        heavy = {(tree, name): _heavy(_run(src, argv, importtime=True)[1])
                 for tree, src in trees.items() for name, argv in probed}
        baseline = statistics.median(
            _run_python(["-c", "import numpy"]) for _ in range(args.repeats))
    rows = ["| command | before, s | now, s | now / before |", "|---|---|---|---|"]
    for name, _ in jobs:
        n = statistics.median(times["now", name])
        if times["before", name]:
            b = statistics.median(times["before", name])
            rows.append(f"| `{name}` | {b:.2f} | {n:.2f} | {n / b:.2f} |")
        else:
            rows.append(f"| `{name}` | - | {n:.2f} | |")
    imported = [f"- `{name}` imports: before {', '.join(heavy['before', name]) or 'none of them'}"
                f"; now {', '.join(heavy['now', name]) or 'none of them'}"
                for name, _ in probed]
    body = "\n".join([
        "## Start-up: `--help` and a nominal flight (issue 32, item 2)", "",
        f"`python bench/bench_startup.py --before {args.before} --repeats {args.repeats}"
        f"{' --fly' if args.fly else ''}` ({machine_line()}): wall time of each command in a "
        f"fresh interpreter, median of {args.repeats}, the two trees alternating (same load); "
        f"`python -c 'import numpy'` alone took {baseline:.2f} s.", "", *rows, "",
        f"Heavy libraries ({', '.join(HEAVY)}) imported, from `python -X importtime`:",
        *imported])
    print(body)
    if args.write:
        update_section(args.write, "bench_startup", body)


def _run_python(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], check=True)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
