"""Side-by-side timing of two checkouts of admbench (``python -m benchmarks.baseline inference|train
--baseline PATH``).

On a shared machine absolute times drift with the load from minute to minute, so a speed claim is
a ratio measured in one run: the code under test and the baseline each run in their own Python
process (``PYTHONPATH`` set to the checkout's root, so the same ``import admbench`` loads either
one), and the parent asks them in turns for blocks of timed calls, alternating which goes first.
Both see the same load, and the ratio of their medians is what ``--baseline`` reports.

The worker (:mod:`benchmarks.timing_worker`, run by path from this checkout) touches only
APIs that the baseline has too, so the baseline needs no copy of it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import click
import numpy as np

from admbench.bench.inference import timing_options
from admbench.bench.train import step_options
from admbench.errors import AdmbenchError
from benchmarks import Lab, timing_worker


class CodeWorker:
    """One Python process importing admbench from ``root``, answering :mod:`timing_worker` ops."""

    def __init__(self, root: Path, threads: int | None, label: str) -> None:
        root = Path(root).resolve()
        if not (root / "admbench" / "__init__.py").is_file():
            raise AdmbenchError("not an admbench checkout (no admbench/__init__.py)", root)
        self.label = label
        env = {**os.environ, "PYTHONPATH": str(root)}
        script = f"import runpy; runpy.run_path({str(Path(timing_worker.__file__))!r}, run_name='__main__')"
        args = [sys.executable, "-c", script] + ([str(threads)] if threads else [])
        self._proc = subprocess.Popen(args, env=env, cwd=str(root), stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True)

    def call(self, op: str, **kwargs: Any) -> Any:
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write(json.dumps({"op": op, **kwargs}) + "\n")
        self._proc.stdin.flush()
        line = self._proc.stdout.readline()
        if not line:
            raise AdmbenchError(f"the {self.label} worker exited during {op}")
        res = json.loads(line)
        if "error" in res:
            raise AdmbenchError(f"the {self.label} worker failed in {op}: {res['error']}")
        return res["ok"]

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        self._proc.wait(timeout=60)


def pair(baseline: Path, threads: int | None) -> tuple[CodeWorker, CodeWorker]:
    """(this checkout's worker, the baseline's worker)."""
    here = Path(__file__).resolve().parents[1]
    return CodeWorker(here, threads, "current"), CodeWorker(baseline, threads, "baseline")


def interleaved(workers: tuple[CodeWorker, CodeWorker], rounds: int, op: str, **kwargs: Any) -> list[list[Any]]:
    """``rounds`` calls of ``op`` on each worker, alternating which one goes first; results per worker."""
    out: list[list[Any]] = [[], []]
    for r in range(rounds):
        order = (0, 1) if r % 2 == 0 else (1, 0)
        for i in order:
            out[i].append(workers[i].call(op, **kwargs))
    return out


def inference_side_by_side(baseline: Path, hidden: int = 128, k: int = 6, actors: int = 33, lanes: int = 450,
                           repeats: int = 30, warmup: int = 3, slow_repeats: int = 3, rounds: int = 6,
                           samplers: tuple[str, ...] | None = None, threads: int | None = None,
                           seed: int = 0) -> dict[str, object]:
    """This checkout against ``baseline`` (another checkout's root), each in its own process,
    synthetic scene, CPU: every sampler's calls are split into ``rounds`` blocks that alternate
    between the two (which goes first alternates too), so both see the same load; the component
    split is taken ``rounds`` times each way. Returns medians per side and their ratios."""
    from admbench.bench.inference import DEFAULT_SAMPLERS, parse_spec
    from admbench.core.provenance import machine_description

    load = [os.getloadavg()[0]]
    workers = pair(baseline, threads)
    try:
        setup = {"hidden": hidden, "k": k, "actors": actors, "lanes": lanes, "seed": seed}
        for w in workers:
            w.call("setup_inference", **setup)
        results: dict[str, dict[str, float]] = {}
        for spec in samplers or DEFAULT_SAMPLERS:
            name, steps = parse_spec(spec)
            slow = steps > 100
            r = min(rounds, slow_repeats) if slow else rounds  # a slow sampler: one call per round
            n = 1 if slow else max(1, repeats // rounds)
            per = interleaved(workers, r, "time_inference", sampler=name, steps=steps,
                              warmup=0 if slow else warmup, n=n)
            row: dict[str, float] = {"steps": steps, "repeats": n * r}
            for side, blocks in zip(("now", "base"), per):
                wall = np.concatenate([b["wall"] for b in blocks])
                cpu = np.concatenate([b["cpu"] for b in blocks])
                row[f"{side}_median_ms"] = float(np.median(wall))
                row[f"{side}_min_ms"] = float(wall.min())
                row[f"{side}_cpu_ms"] = float(np.median(cpu))
            row["ratio"] = row["now_median_ms"] / row["base_median_ms"]
            results[spec] = row
            load.append(os.getloadavg()[0])
        splits = interleaved(workers, rounds, "split_inference", warmup=1)
        split = {part: {"now": float(np.median([s[part] for s in splits[0]])),
                        "base": float(np.median([s[part] for s in splits[1]]))} for part in splits[0][0]}
    finally:
        for w in workers:
            w.close()
    load.append(os.getloadavg()[0])
    return {"machine": machine_description(), "device": "cpu", "baseline": str(baseline), "hidden": hidden,
            "k": k, "actors": actors, "lanes": lanes, "threads": threads, "rounds": rounds, "results": results,
            "split_ms": split, "load_avg_1m": [round(x, 2) for x in load]}


def print_inference(out: dict) -> None:  # noqa: ANN001
    click.echo(f"machine: {json.dumps(out['machine'])}  device: cpu, threads {out['threads']}")
    click.echo(f"synthetic scene, {out['actors']} actors, {out['lanes']} lane segments; hidden {out['hidden']}, "
               f"K {out['k']}, AGENT only; baseline {out['baseline']}; {out['rounds']} interleaved rounds")
    res = out["results"]
    now_adm = res.get("adm-5", {}).get("now_median_ms")
    base_adm = res.get("adm-5", {}).get("base_median_ms")
    click.echo(f"{'sampler':>10s} {'base ms':>9s} {'now ms':>9s} {'now/base':>9s} {'base CPU':>9s} {'now CPU':>9s} "
               f"{'base xADM':>9s} {'now xADM':>9s} {'n':>4s}")
    for spec, r in res.items():
        bx = f"{r['base_median_ms'] / base_adm:9.1f}" if base_adm else f"{'-':>9s}"
        nx = f"{r['now_median_ms'] / now_adm:9.1f}" if now_adm else f"{'-':>9s}"
        click.echo(f"{spec:>10s} {r['base_median_ms']:>9.1f} {r['now_median_ms']:>9.1f} {r['ratio']:>9.2f} "
                   f"{r['base_cpu_ms']:>9.1f} {r['now_cpu_ms']:>9.1f} {bx} {nx} {r['repeats']:>4d}")
    click.echo("ADM-5 split (median wall ms over the rounds):")
    for part, v in out["split_ms"].items():
        click.echo(f"  {part:>15s} base {v['base']:8.1f}  now {v['now']:8.1f}  now/base {v['now'] / v['base']:5.2f}")
    click.echo(f"load average (1 min) during the run: {out['load_avg_1m']}")


def train_side_by_side(shards: Path, baseline: Path, model_name: str, hidden: int, *, stage: int = 1,
                       steps: int = 6, warmup: int = 1, rounds: int = 3, batch_size: int = 32, split: str = "train",
                       threads: int | None = None, seed: int = 0) -> dict[str, Any]:
    """This checkout against ``baseline`` on CPU, each in its own process: the same first batches of
    the shuffled loader (decoded once, cycled), the same seeds per step, ``rounds`` interleaved blocks
    of ``steps // rounds`` steps each. Per side: median ms of forward, backward and optimiser step,
    scenes/s, and the step losses (which must agree: the same seed gives the same loss)."""
    load = [os.getloadavg()[0]]
    workers = pair(baseline, threads)
    try:
        setup = {"shards": str(shards), "split": split, "model": model_name, "hidden": hidden, "stage": stage,
                 "batch_size": batch_size, "seed": seed, "distinct_batches": max(1, steps)}
        info = [w.call("setup_train", **setup) for w in workers]
        for w in workers:
            if warmup:
                w.call("time_train", warmup=warmup, n=0)
        per = interleaved(workers, rounds, "time_train", warmup=0, n=max(1, steps // rounds))
    finally:
        for w in workers:
            w.close()
    load.append(os.getloadavg()[0])
    out: dict[str, Any] = {"model": model_name, "hidden": hidden, "stage": stage, "batch_size": batch_size,
                           "parameters": info[0]["parameters"], "load_avg_1m": [round(x, 2) for x in load]}
    for side, blocks in zip(("now", "base"), per):
        rows = [r for b in blocks for r in b["rows"]]
        parts = {k: float(np.median([r[k] for r in rows])) for k in ("forward", "backward", "optimizer")}
        total = sum(r["forward"] + r["backward"] + r["optimizer"] for r in rows) / 1000.0
        out[side] = {**parts, "steps": len(rows), "scenes_per_s": sum(r["scenes"] for r in rows) / total,
                     "losses": [r["loss"] for r in rows]}
    out["speedup"] = out["now"]["scenes_per_s"] / out["base"]["scenes_per_s"]
    n = min(len(out["now"]["losses"]), len(out["base"]["losses"]))
    out["max_loss_diff"] = float(max(abs(a - b) for a, b in zip(out["now"]["losses"][:n], out["base"]["losses"][:n])))
    return out


@click.group(cls=Lab, context_settings={"help_option_names": ["-h", "--help"]})
def cli() -> None:
    """This checkout timed side by side with another checkout of admbench (CPU, interleaved rounds)."""


_BASELINE = click.option("--baseline", required=True, type=click.Path(path_type=Path, file_okay=False, exists=True),
                         help="Root of another admbench checkout, timed side by side with this one.")


@cli.command("inference")
@_BASELINE
@timing_options
@click.option("--threads", type=int, default=None, help="torch.set_num_threads in both workers (default: torch's).")
@click.option("--rounds", default=6, show_default=True, help="Interleaved blocks per sampler.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def inference(baseline: Path, hidden: int, k: int, actors: int, lanes: int, repeats: int, warmup: int,
              slow_repeats: int, samplers: tuple[str, ...], threads: int | None, rounds: int, as_json: bool) -> None:
    """Forecast latency of one synthetic scene's AGENT per sampler, both checkouts, with their ratio."""
    out = inference_side_by_side(baseline, hidden, k, actors, lanes, repeats, warmup, slow_repeats, rounds,
                                 samplers or None, threads)
    if as_json:
        click.echo(json.dumps(out, indent=2))
    else:
        print_inference(out)


@cli.command("train")
@_BASELINE
@step_options
@click.option("--num-threads", type=int, help="torch.set_num_threads in both workers (default: torch's).")
@click.option("--rounds", default=3, show_default=True, type=int, help="Interleaved blocks.")
def train(baseline: Path, shards: Path, split: str, hidden: str, models: str, stage: int, steps: int, warmup: int,
          batch_size: int, num_threads: int | None, rounds: int) -> None:
    """Training step time (same batches and seeds) per (model, hidden), both checkouts, with the ratio."""
    from admbench.core.provenance import machine_description

    try:
        sizes = [int(h) for h in hidden.split(",") if h.strip()]
    except ValueError as exc:
        raise AdmbenchError(f"--hidden must be comma-separated integers, got {hidden!r}") from exc
    if steps < 1 or not sizes:
        raise AdmbenchError("--steps must be >= 1 and --hidden must name at least one size")
    click.echo(f"machine: {json.dumps(machine_description())}  device: cpu, threads {num_threads}; "
               f"baseline {baseline}; {rounds} interleaved rounds, batch {batch_size}, stage {stage}")
    for m in (m.strip() for m in models.split(",") if m.strip()):
        for h in sizes:
            r = train_side_by_side(shards, baseline, m, h, stage=stage, steps=steps, warmup=warmup, rounds=rounds,
                                   batch_size=batch_size, split=split, threads=num_threads)
            click.echo(f"{m} hidden {h}: scenes/s base {r['base']['scenes_per_s']:.2f} now "
                       f"{r['now']['scenes_per_s']:.2f} (x{r['speedup']:.2f}); max |loss now - base| "
                       f"{r['max_loss_diff']:.2e}; load {r['load_avg_1m']}")
            for part in ("forward", "backward", "optimizer"):
                shares = [r[side][part] / sum(r[side][p] for p in ("forward", "backward", "optimizer"))
                          for side in ("base", "now")]
                click.echo(f"  {part:>9s} ms/step base {r['base'][part]:8.1f} ({100 * shares[0]:4.1f} %)  now "
                           f"{r['now'][part]:8.1f} ({100 * shares[1]:4.1f} %)  now/base "
                           f"{r['now'][part] / r['base'][part]:5.2f}")


if __name__ == "__main__":
    cli(prog_name="python -m benchmarks.baseline")
