"""The timed operations of the side-by-side timing (:mod:`benchmarks.baseline`), as a worker process.

Run as a script (:class:`benchmarks.baseline.CodeWorker` does, with ``PYTHONPATH`` at any
checkout) it reads one JSON request per line on stdin and answers one JSON line on stdout. It
imports only what every checkout since the first benchmarks has (``build_model``, ``collate``,
``random_scene``, ``predict``/``encode``/``estimator``/``run``/``heads``, ``losses``,
``open_loader``, ``build_optimizer``), so one copy times the current code and a baseline alike.
Times are wall ms (``perf_counter``); ``time_inference`` adds process CPU ms (all threads).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

state: dict[str, Any] = {}


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """(fn(), wall ms, process CPU ms)."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - w) * 1000.0, (time.process_time() - c) * 1000.0


def own_memory_policy() -> None:
    """Keep freed memory when the checkout under test does so itself (its training loop and
    forecasts call ``admbench.core.memory.retain_freed_memory``); a checkout before that runs with
    glibc's defaults, as its own commands do."""
    try:
        from admbench.core.memory import retain_freed_memory
    except ImportError:
        return
    retain_freed_memory()


def setup_inference(a: dict[str, Any]) -> dict[str, Any]:
    """The benchmark's model (untrained, seeded) and its one-scene batch."""
    from admbench.data.batch import collate
    from admbench.models.random_scene import random_scene
    from admbench.models.zoo import build_model

    own_memory_policy()
    torch.manual_seed(a["seed"])
    scene = random_scene(np.random.default_rng(a["seed"]), num_actors=a["actors"], num_lanes=a["lanes"],
                         extent=60.0)
    state.update(batch=collate([scene]), k=a["k"], gen=torch.Generator().manual_seed(a["seed"]),
                 model=build_model("adm", {"hidden": a["hidden"], "num_modes": a["k"]}).eval())
    return {"actors": scene.num_actors}


def time_inference(a: dict[str, Any]) -> dict[str, list[float]]:
    """Wall and CPU ms of ``a["n"]`` forecasts with sampler ``a["sampler"]`` after ``a["warmup"]``."""
    m, b, k, name = state["model"], state["batch"], state["k"], a["sampler"]
    steps = a["steps"] if name == "ddim" else None

    def call() -> None:
        with torch.inference_mode():
            m.predict(b, k=k, sampler=name, steps=steps, generator=state["gen"])

    out: dict[str, list[float]] = {"wall": [], "cpu": []}
    for i in range(a["warmup"] + a["n"]):
        _, wall, cpu = timed(call)
        if i >= a["warmup"]:
            out["wall"].append(wall)
            out["cpu"].append(cpu)
    return out


def _split_module() -> Any:
    """admbench/bench/split.py of the checkout holding this worker, loaded by path: it imports nothing
    of admbench, so both sides' forecasts are split by the same code, whichever admbench is imported."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "admbench" / "bench" / "split.py"
    spec = importlib.util.spec_from_file_location("_admbench_split", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def split_inference(a: dict[str, Any]) -> dict[str, float]:
    """``component_split`` (admbench/bench/split.py) of the set-up model."""
    return _split_module().component_split(state["model"], state["batch"], state["k"], state["gen"], a["warmup"])


def setup_train(a: dict[str, Any]) -> dict[str, Any]:
    """A seeded model at ``a["hidden"]`` in stage ``a["stage"]``, its AdamW, and the first
    ``a["distinct_batches"]`` batches of the shuffled loader, decoded once (cycled by time_train)."""
    from admbench.models.checkpoint import build_model_from_dict
    from admbench.training.loop import open_loader
    from admbench.training.optim import build_optimizer

    own_memory_policy()
    torch.manual_seed(a["seed"])
    model = build_model_from_dict(a["model"], {"hidden": a["hidden"]})
    params = model.configure_stage(a["stage"])
    model.train()
    loader = open_loader(a["shards"], a["split"], a["batch_size"], shuffle=True, seed=a["seed"], rank=0,
                         world_size=1, drop_last=False)
    batches = [b for _, b in zip(range(a["distinct_batches"]), loader)]
    state.update(model=model, stage=a["stage"], batches=batches, next=0,
                 opt=build_optimizer(model, params, lr=5e-4, weight_decay=1e-4))
    return {"batches": len(batches), "parameters": sum(p.numel() for p in params)}


def time_train(a: dict[str, Any]) -> dict[str, list[dict[str, float]]]:
    """Per step wall ms of forward (``losses``), backward and the optimiser step, with the step's
    scenes and loss; the global RNG is seeded per step so two checkouts draw the same t and noise."""
    m, opt, stage = state["model"], state["opt"], state["stage"]
    rows = []
    for i in range(a["warmup"] + a["n"]):
        batch = state["batches"][state["next"] % len(state["batches"])]
        state["next"] += 1
        torch.manual_seed(1000 + state["next"])
        loss, fwd, _ = timed(lambda: m.losses(batch, stage)["loss"])  # noqa: B023 - called at once
        opt.zero_grad(set_to_none=True)
        _, bwd, _ = timed(loss.backward)
        _, step, _ = timed(opt.step)
        if i >= a["warmup"]:
            rows.append({"forward": fwd, "backward": bwd, "optimizer": step, "scenes": batch.num_scenes,
                         "loss": loss.item()})
    return {"rows": rows}


OPS = {f.__name__: f for f in (setup_inference, time_inference, split_inference, setup_train, time_train)}


def serve() -> None:
    """Answer requests from stdin until it closes (argv[1]: torch threads)."""
    if len(sys.argv) > 1:
        torch.set_num_threads(int(sys.argv[1]))
    for line in sys.stdin:
        req = json.loads(line)
        try:
            res = {"ok": OPS[req["op"]](req)}
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it as one line
            res = {"error": f"{type(exc).__name__}: {exc}"}
        sys.stdout.write(json.dumps(res) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    serve()
