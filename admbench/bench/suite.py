"""``admbench bench all``: every speed and size figure the docs quote, on the machine at hand, in one command.

Each benchmark runs as its own ``python -m admbench ...`` process (a fresh interpreter, as a user runs
it: the converter's process tree, torch's threads and the allocator start clean for every figure),
its output written to ``OUT/<step>.txt``. ``OUT/summary.md`` names the machine (CPU, cores, torch,
accelerator), the load average around each step, every command exactly as it ran, its exit status and
wall clock, and the last lines of its output, where each benchmark prints its figures; ``summary.json``
holds the same. The inputs the benchmarks need (a synthetic Argoverse 1 and Argoverse 2 city, their
Parquet shards) are written under ``OUT/work`` first unless ``--root`` names real Argoverse 1 data.

``--quick`` runs every step at small sizes (hidden 32, a few hundred scenes, few repeats): minutes
on 2 cores, a check that the suite works, not figures to quote. docs/benchmarks.md reads the output.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import click

from admbench.errors import AdmbenchError


@dataclass(frozen=True)
class Step:
    name: str
    args: tuple[str, ...]  # after ``admbench``
    what: str  # the figure it gives, as the docs name it


@dataclass
class Ran:
    step: Step
    code: int
    seconds: float
    load_before: tuple[float, ...]
    load_after: tuple[float, ...]
    tail: list[str]


def plan(out: Path, root: Path | None = None, quick: bool = False, threads: int = 2) -> list[Step]:
    """The suite's steps in order (inputs first), each a command line of ``admbench``."""
    work = out / "work"
    n = 300 if quick else 2000
    hidden = "32" if quick else "128"
    t = str(threads)
    av1 = root if root is not None else work / "av1"
    maps = av1 / "map_files"
    steps: list[Step] = []
    if root is None:
        steps.append(Step("input-av1-city", ("synth", "--out", str(av1), "--scenes", str(n), "--workers", t,
                                             "--overwrite", "--json"), "a synthetic Argoverse 1 city"))
    steps += [
        Step("input-av2-city", ("synth", "--format", "av2", "--out", str(work / "av2"), "--scenes", str(n),
                                "--workers", t, "--overwrite", "--json"), "a synthetic Argoverse 2 city"),
        Step("synth", ("bench", "synth", "--scenes", str(n), "--repeat", "1" if quick else "3"),
             "synthetic city: scenes/s"),
        Step("convert-av1-end-to-end", ("convert", "--root", str(av1), "--maps", str(maps), "--out",
                                        str(work / "shards"), "--workers", t, "--no-mcap-viz", "--overwrite"),
             "convert end to end, viz off: the step's wall clock (scenes/s = scenes / seconds)"),
        Step("convert-av1", ("bench", "convert", "--root", str(av1), "--maps", str(maps), "--workers", t),
             "convert: floor, steady rate viz off / on, start-up, tree peak, CPU ms a scene, stage profile, bytes"),
        Step("convert-av2", ("bench", "convert", "--dataset", "av2", "--root", str(work / "av2"), "--workers", t),
             "convert Argoverse 2: the same"),
        Step("maps", ("maps", "bench", "--maps", str(maps), *(("--quick",) if quick else ())),
             "HD map load and lane box query"),
        Step("loader", ("bench", "loader", "--shards", str(work / "shards"), "--split", "train",
                        "--repeat", "1" if quick else "3"), "loader: scenes/s streaming and cached"),
        Step("inference", ("bench", "inference", "--hidden", hidden, "--threads", t, "--floor",
                           *(("--repeats", "3", "--warmup", "1", "--slow-repeats", "1") if quick else
                             ("--slow-repeats", "3"))),
             "ADM-5, DDIM, DDPM-1000 latency and the ratio, with the floor of exact work"),
        Step("samplers", ("bench", "samplers", "--hidden", hidden, "--threads", "1",
                          "--rounds", "3" if quick else "30"), "DPM-Solver++-5 against DDIM-5"),
        Step("train", ("bench", "train", "--shards", str(work / "shards"), "--hidden", hidden,
                       "--steps", "1" if quick else "3", "--warmup", "1", "--num-threads", t, "--floor"),
             "training scenes/s at batch 32 and its ceiling"),
        Step("eval", ("bench", "eval", "--hidden", hidden, "--threads", "1", "--scenes", "8" if quick else "64",
                      "--rounds", "1" if quick else "2"), "evaluation scenes/s, batched and scene by scene"),
    ]
    return steps


def _load() -> tuple[float, ...]:
    try:
        return tuple(round(x, 2) for x in os.getloadavg())
    except OSError:
        return ()


def run_step(step: Step, out: Path) -> Ran:
    """Run one step in a fresh ``python -m admbench`` process, its output to ``out/<name>.txt``."""
    before = _load()
    t0 = time.perf_counter()
    log = out / f"{step.name}.txt"
    with open(log, "w") as fh:
        fh.write(f"$ admbench {' '.join(step.args)}\n")
        fh.flush()
        code = subprocess.call([sys.executable, "-m", "admbench", *step.args], stdout=fh, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - t0
    lines = [ln for ln in log.read_text(errors="replace").splitlines()[1:] if ln.strip()]
    return Ran(step, code, seconds, before, _load(), lines[-12:])


def write_summary(out: Path, machine: dict[str, object], ran: list[Ran], quick: bool) -> Path:
    """``summary.md`` and ``summary.json`` of a suite run."""
    from admbench.core.atomic import write_text_atomic
    from admbench.core.provenance import provenance

    prov = provenance()
    head = ("# admbench bench all" + (" --quick (SMOKE TEST: small sizes; its figures are not results)" if quick
                                      else ""))
    lines = [head, "",
             f"- machine: {machine.get('cpu')}, {machine.get('cores')} cores, python {machine.get('python')}, "
             f"torch {machine.get('torch')}" + (f", {machine['cuda_device']}" if machine.get("cuda_device") else ""),
             f"- admbench {prov['admbench_version']} at {prov['git_revision']}; finished "
             f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}",
             "- each step ran as its own process; its whole output is `<step>.txt` beside this file", ""]
    for r in ran:
        status = "ok" if r.code == 0 else f"FAILED (exit {r.code})"
        lines += [f"## {r.step.name}: {r.step.what}", "",
                  f"`admbench {' '.join(r.step.args)}`: {status}, {r.seconds:.1f} s, load average "
                  f"{'/'.join(map(str, r.load_before)) or '?'} before, {'/'.join(map(str, r.load_after)) or '?'} after",
                  "", "```", *r.tail, "```", ""]
    write_text_atomic(out / "summary.json", json.dumps(
        {"machine": machine, "quick": quick, **prov,
         "steps": [{**asdict(r.step), "code": r.code, "seconds": r.seconds, "load_before": r.load_before,
                    "load_after": r.load_after, "tail": r.tail} for r in ran]}, indent=2) + "\n")
    path = out / "summary.md"
    write_text_atomic(path, "\n".join(lines).rstrip() + "\n")
    return path


def run_suite(out: Path, root: Path | None = None, quick: bool = False, threads: int = 2,
              only: tuple[str, ...] = (), runner: Callable[[Step, Path], Ran] = run_step,
              say: Callable[[str], None] = lambda m: click.echo(m, err=True)) -> list[Ran]:
    """Run the plan (or the steps named in ``only``, with the inputs they need) and write the summary."""
    from admbench.core.provenance import machine_description

    if root is not None and not (root / "map_files").is_dir():
        raise AdmbenchError("not an Argoverse 1 root: no map_files folder", root)
    steps = plan(out, root, quick, threads)
    names = [s.name for s in steps]
    unknown = [n for n in only if n not in names]
    if unknown:
        raise AdmbenchError(f"no step {', '.join(unknown)} (steps: {', '.join(names)})")
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_description()
    ran: list[Ran] = []
    for i, step in enumerate(steps, 1):
        if only and step.name not in only and not step.name.startswith(("input-", "convert-av1-end")):
            continue
        say(f"[bench all {i}/{len(steps)}] {step.name}: admbench {' '.join(step.args)}")
        r = runner(step, out)
        say(f"[bench all {i}/{len(steps)}] {step.name}: {'ok' if r.code == 0 else f'exit {r.code}'} in "
            f"{r.seconds:.1f} s")
        ran.append(r)
        if r.code != 0 and step.name.startswith("input-"):
            break  # the benchmarks after it have no input
    write_summary(out, machine, ran, quick)
    return ran


@click.command("all")
@click.option("--out", required=True, type=click.Path(path_type=Path, file_okay=False),
              help="Folder for summary.md / summary.json, each step's output and the inputs (work/).")
@click.option("--root", type=click.Path(path_type=Path, file_okay=False, exists=True),
              help="A real Argoverse 1 root (with map_files) for the convert, map, loader and train figures "
              "(default: a synthetic city written first).")
@click.option("--quick", is_flag=True, help="Every step at small sizes: a check of the suite, not figures.")
@click.option("--threads", default=2, show_default=True, type=click.IntRange(min=1),
              help="Workers and torch threads of the steps that take them.")
@click.option("--only", multiple=True, help="Run only this step (repeatable; the inputs still run).")
def command(out: Path, root: Path | None, quick: bool, threads: int, only: tuple[str, ...]) -> None:
    """Run every speed and size benchmark the docs quote and write them with the machine's description."""
    ran = run_suite(out, root, quick, threads, only)
    failed = [r.step.name for r in ran if r.code != 0]
    click.echo(f"wrote {out / 'summary.md'} ({len(ran)} steps" + (f"; failed: {', '.join(failed)})" if failed else ")"))
    if failed:
        raise click.exceptions.Exit(1)
