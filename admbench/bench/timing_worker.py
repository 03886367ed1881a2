"""The timed operations of ``bench inference``/``bench train``, in process or as a worker process.

Run as a script (:class:`admbench.bench.baseline.CodeWorker` does, with ``PYTHONPATH`` at any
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


def adm_parts(model: Any, batch: Any, k: int, generator: torch.Generator | None) -> list[tuple[str, Callable[[], Any]]]:
    """One ADM forecast of the batch's AGENTs as its parts, (name, call) in the order they run:
    encoder with the aggregator, estimator, the gamma denoising steps, heads. Each call leaves what
    the next one reads, so they are run in this order (under ``torch.inference_mode``)."""
    held: dict[str, Any] = {}
    smp = model.sampler("adm")

    def encoder() -> None:
        held["local"], held["glob"], held["phi"] = model.encode(batch, batch.agent_index)

    def estimator() -> None:
        held["start"] = model.estimator(held["phi"]).prior

    def denoiser() -> None:
        model.run(smp, held["phi"], k, start=held["start"], generator=generator)

    def heads() -> None:
        model.heads.logits(model.heads.features(held["local"], held["glob"])).softmax(-1)

    return [("encoder", encoder), ("estimator", estimator), ("denoiser steps", denoiser), ("heads", heads)]


def component_split(model: Any, batch: Any, k: int, generator: torch.Generator | None,
                    warmup: int = 2) -> dict[str, float]:
    """Wall ms of each part of one ADM forecast (:func:`adm_parts`), after ``warmup`` untimed ones."""
    out: dict[str, float] = {}
    parts = adm_parts(model, batch, k, generator)
    with torch.inference_mode():
        for _ in range(warmup + 1):
            for name, call in parts:
                _, out[name], _ = timed(call)
    return out


def split_inference(a: dict[str, Any]) -> dict[str, float]:
    """:func:`component_split` of the set-up model."""
    return component_split(state["model"], state["batch"], state["k"], state["gen"], a["warmup"])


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
