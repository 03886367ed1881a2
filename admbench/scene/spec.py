"""The one description of a forecasting dataset's time axis and vocabulary.

Everything that used to hard-code Argoverse 1's 20 observed / 30 future steps (the scene contract,
the HiVT framing, the shards, the models, the metrics and the tables) reads a
:class:`DatasetSpec` instead, so that Argoverse 2 (50 observed / 60 future at 10 Hz) runs through
the same code. A shard records the spec's ``name``; a reader looks the spec up by that name and
refuses a shard whose arrays disagree with it.

The spec lives in ``scene/`` (not ``datasets/``) because the scene contract itself needs it and
``scene`` comes before ``datasets`` in the import order.
"""

from __future__ import annotations

from dataclasses import dataclass

from admbench.errors import AdmbenchError


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset's time axis (steps at ``hz``) and its object-type vocabulary.

    ``now`` is the index of the last observed step: HiVT's scene frame, the lane query and the
    future offsets ``y`` all refer to it (step 19 for AV1, step 49 for AV2).
    """

    name: str  # "argoverse1" | "argoverse2": the value of the shard's ``dataset`` field
    num_history: int  # observed steps
    num_future: int  # steps to forecast
    hz: float  # samples per second
    object_types: tuple[str, ...]  # Scene.object_types holds indices into this tuple

    @property
    def num_steps(self) -> int:
        return self.num_history + self.num_future

    @property
    def now(self) -> int:
        """Index of the last observed step (the frame of reference of HiVT's local frames)."""
        return self.num_history - 1

    @property
    def horizon_s(self) -> float:
        """Forecast horizon in seconds (3 s for AV1, 6 s for AV2)."""
        return self.num_future / self.hz


ARGOVERSE1 = DatasetSpec(
    name="argoverse1", num_history=20, num_future=30, hz=10.0, object_types=("AV", "AGENT", "OTHERS")
)
# av2.datasets.motion_forecasting.data_schema.ObjectType, in its declaration order
ARGOVERSE2 = DatasetSpec(
    name="argoverse2",
    num_history=50,
    num_future=60,
    hz=10.0,
    object_types=(
        "vehicle", "pedestrian", "motorcyclist", "cyclist", "bus",
        "static", "background", "construction", "riderless_bicycle", "unknown",
    ),
)
SPECS: dict[str, DatasetSpec] = {s.name: s for s in (ARGOVERSE1, ARGOVERSE2)}
ALIASES: dict[str, str] = {"av1": "argoverse1", "av2": "argoverse2"}


BUILTIN_SPECS = frozenset(SPECS)


def register_spec(spec: DatasetSpec, alias: str) -> None:
    """Make a dataset's spec known by name and alias (called by :func:`admbench.datasets.registry.register`,
    the one place a dataset is added)."""
    SPECS[spec.name] = spec
    ALIASES[alias] = spec.name


def unregister_spec(name: str) -> None:
    """Forget a spec added by :func:`register_spec`."""
    if name in BUILTIN_SPECS:
        raise ValueError(f"{name!r} is built in")
    del SPECS[name]
    for alias in [a for a, n in ALIASES.items() if n == name]:
        del ALIASES[alias]


def dataset_spec(name: str) -> DatasetSpec:
    """The spec called ``name`` (``argoverse1``/``av1`` or ``argoverse2``/``av2``); else a user error."""
    spec = SPECS.get(ALIASES.get(name, name))
    if spec is None:
        raise AdmbenchError(f"unknown dataset {name!r} (expected one of {', '.join(SPECS)}, or av1 / av2)")
    return spec
