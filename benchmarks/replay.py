"""The matrix products and random draws of a call, replayed alone: a floor no exact speed-up goes below.

On a CPU a forecast or a training step is bound by its matrix products (``addmm``/``mm``/``bmm``:
about half of the CPU time, docs/models.md). Any change that keeps the outputs to float tolerance
keeps those products (the same operands, the same shapes), and one that keeps them for the same
seed keeps the random draws too (dropout's Bernoulli masks, the samplers' Gaussian noise: the same
numbers of the same generator). So the time those take by themselves, back to back, with nothing
else in between, bounds from below what such a change can reach. This module records which
products and draws a call runs, with their shapes (``torch.profiler`` with ``record_shapes``: the
public way to see the backward pass's products too), and replays them on fresh tensors of the same
shapes (products into preallocated outputs). What the replay leaves out (LayerNorm, softmax,
gathers, the bias broadcast of a fresh output, dispatch) is all work the real call does as well, so
the replayed time is a lower bound; operand strides are not recorded, and MKL runs a transposed
operand at the same speed to within a few per cent, which the replay does not model.

``gemm_rate`` measures the machine's best matrix-product throughput (one large square product) at
the current thread count, to say how far these small products are from the hardware's own limit.
:mod:`benchmarks.floor` applies this to a forecast and a training step.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
import torch

# profiler names of the products and the operand positions of (bias, a, b); bias None for mm/bmm
_OPERANDS: dict[str, tuple[int | None, int, int]] = {
    "aten::mm": (None, 0, 1),
    "aten::bmm": (None, 0, 1),
    "aten::addmm": (0, 1, 2),
    "aten::addmm_": (0, 1, 2),
    "aten::_addmm_activation": (0, 1, 2),
    "aten::baddbmm": (0, 1, 2),
}


@dataclass(frozen=True)
class Product:
    """One matrix product as recorded: ``a @ b`` (batched when 3-D), plus a bias when present."""

    op: str
    a: tuple[int, ...]
    b: tuple[int, ...]
    bias: tuple[int, ...] | None

    @property
    def macs(self) -> int:
        """Multiply-accumulates: batch x rows x inner x columns."""
        batch = self.a[0] if len(self.a) == 3 else 1
        return batch * self.a[-2] * self.a[-1] * self.b[-1]


_DRAWS = ("aten::bernoulli_", "aten::normal_", "aten::uniform_")


@dataclass(frozen=True)
class Draw:
    """One in-place random fill as recorded: its tensor's shape, and p for a Bernoulli draw."""

    op: str
    shape: tuple[int, ...]
    p: float | None = None

    @property
    def elements(self) -> int:
        return int(np.prod(self.shape))


def _has_ancestor_in(event, names: dict[str, object] | tuple[str, ...]) -> bool:  # noqa: ANN001 - FunctionEvent
    parent = event.cpu_parent
    while parent is not None:
        if parent.name in names:
            return True
        parent = parent.cpu_parent
    return False


def _profile(fn: Callable[[], object]) -> list:  # FunctionEvents in the order they started
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU], record_shapes=True) as prof:
        fn()
    return sorted(prof.events(), key=lambda e: e.time_range.start)


def capture(fn: Callable[[], object]) -> tuple[list[Product], list[Draw]]:
    """The outermost matrix products and random draws ``fn()`` runs, each in the order it runs them
    (forward and, when ``fn`` calls ``backward()``, the autograd engine's)."""
    events = _profile(fn)
    draws = []
    for e in events:
        if e.name in _DRAWS and not _has_ancestor_in(e, _DRAWS):
            p = None
            if e.name == "aten::bernoulli_":
                p = e.concrete_inputs[1]
                if not isinstance(p, float):
                    raise ValueError(f"{e.name}: a tensor of probabilities is not replayed (inputs {e.input_shapes})")
            draws.append(Draw(e.name, tuple(e.input_shapes[0]), p))
    return _products(events), draws


def _products(events: list) -> list[Product]:
    products = []
    for e in (e for e in events if e.name in _OPERANDS and not _has_ancestor_in(e, _OPERANDS)):
        bias_at, a_at, b_at = _OPERANDS[e.name]
        shapes = [tuple(s) for s in e.input_shapes]
        a, b = shapes[a_at], shapes[b_at]
        if len(a) not in (2, 3) or len(a) != len(b) or a[-1] != b[-2]:
            raise ValueError(f"{e.name}: unexpected operand shapes {a} x {b}")
        products.append(Product(e.name, a, b, None if bias_at is None else shapes[bias_at]))
    return products


def _replay_calls(products: list[Product]) -> list[Callable[[], object]]:
    """One closure per product over operands and an output shared by every product of its shapes
    (values do not change a product's time; random ones keep denormals out)."""
    operands: dict[tuple[int, ...], torch.Tensor] = {}

    def tensor(shape: tuple[int, ...]) -> torch.Tensor:
        if shape not in operands:
            operands[shape] = torch.randn(shape)
        return operands[shape]

    outputs: dict[tuple[int, ...], torch.Tensor] = {}
    calls: list[Callable[[], object]] = []
    for p in products:
        out_shape = (*p.a[:-1], p.b[-1])
        out = outputs.setdefault(out_shape, torch.empty(out_shape))
        a, b = tensor(p.a), tensor(p.b)
        batched = len(p.a) == 3
        if p.bias is None:
            mm = torch.bmm if batched else torch.mm
            calls.append(lambda mm=mm, a=a, b=b, out=out: mm(a, b, out=out))
        else:
            bias = tensor(p.bias)
            addmm = torch.baddbmm if batched else torch.addmm
            calls.append(lambda addmm=addmm, bias=bias, a=a, b=b, out=out: addmm(bias, a, b, out=out))
    return calls


def _pass_times(calls: list[Callable[[], object]], repeats: int, warmup: int) -> list[float]:
    """Wall ms of each of ``repeats`` passes over ``calls`` after ``warmup`` untimed ones."""
    ms = []
    with torch.inference_mode():
        for i in range(warmup + repeats):
            t0 = time.perf_counter()
            for call in calls:
                call()
            if i >= warmup:
                ms.append((time.perf_counter() - t0) * 1e3)
    return ms


def replay_ms(products: list[Product], repeats: int = 15, warmup: int = 2) -> float:
    """Median wall ms of running ``products`` back to back (``warmup`` untimed passes first)."""
    return float(np.median(_pass_times(_replay_calls(products), repeats, warmup))) if products else 0.0


def draws_ms(draws: Sequence[Draw], repeats: int = 15, warmup: int = 2) -> float:
    """Median wall ms of making ``draws`` back to back, each into a tensor of its shape (shared by
    the draws of one shape) from the default generator."""
    buffers: dict[tuple[int, ...], torch.Tensor] = {}
    fills: list[Callable[[], object]] = []
    for d in draws:
        t = buffers.setdefault(d.shape, torch.empty(d.shape))
        fills.append(partial(t.bernoulli_, d.p) if d.op == "aten::bernoulli_"
                     else t.normal_ if d.op == "aten::normal_" else t.uniform_)
    return float(np.median(_pass_times(fills, repeats, warmup))) if fills else 0.0


def summarise(products: list[Product], draws: Sequence[Draw] = (), repeats: int = 15) -> dict[str, float]:
    """{"products": count, "gmac": total, "replay_ms": median replay of the products, "draws":
    count, "draw_elements", "draw_ms": median replay of the draws, "floor_ms": the two together}."""
    product_ms, draw_ms = replay_ms(products, repeats), draws_ms(draws, repeats)
    return {"products": len(products), "gmac": sum(p.macs for p in products) / 1e9, "replay_ms": product_ms,
            "draws": len(draws), "draw_elements": sum(d.elements for d in draws), "draw_ms": draw_ms,
            "floor_ms": product_ms + draw_ms}


def gemm_rate(size: int = 2048, repeats: int = 8) -> float:
    """GMAC/s of the fastest of ``repeats`` ``size`` x ``size`` x ``size`` float32 products at the
    current thread count: the machine's own limit, which small products approach but do not reach
    (2048: large enough that the product's edges and its threads' start cost nothing beside it)."""
    ms = min(_pass_times(_replay_calls([Product("aten::mm", (size, size), (size, size), None)]), repeats, warmup=1))
    return size ** 3 / 1e9 / (ms / 1e3)
