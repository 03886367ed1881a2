"""The registry of datasets: each :class:`~admbench.datasets.base.Dataset` adapter by name and alias.

A dataset is added by writing ``admbench/datasets/<name>/adapter.py`` and naming it in
:data:`BUILTIN` (or, for a dataset outside the package, calling :func:`register`); its spec then
also becomes known to the scene contract (:func:`admbench.scene.spec.dataset_spec`)."""

from __future__ import annotations

from pathlib import Path

from admbench.datasets.argoverse1.adapter import Argoverse1
from admbench.datasets.argoverse2.adapter import Argoverse2
from admbench.datasets.base import Dataset
from admbench.errors import AdmbenchError
from admbench.scene.spec import register_spec, unregister_spec

BUILTIN: tuple[type[Dataset], ...] = (Argoverse1, Argoverse2)
DEFAULT = Argoverse1.spec.name  # what a command converts or inspects when no dataset is named
_BY_NAME: dict[str, Dataset] = {}
_ALIASES: dict[str, str] = {}


def register(dataset: Dataset) -> Dataset:
    """Make ``dataset`` known by its name and alias (and its spec to the scene contract)."""
    if dataset.name in _BY_NAME or dataset.alias in _ALIASES:
        raise ValueError(f"dataset {dataset.name!r} (alias {dataset.alias!r}) is already registered")
    register_spec(dataset.spec, dataset.alias)
    _BY_NAME[dataset.name] = dataset
    _ALIASES[dataset.alias] = dataset.name
    return dataset


def unregister(name: str) -> None:
    """Forget a dataset registered with :func:`register` (the built-in ones stay)."""
    dataset = _BY_NAME[name]
    if type(dataset) in BUILTIN:
        raise ValueError(f"{name!r} is built in")
    del _BY_NAME[name], _ALIASES[dataset.alias]
    unregister_spec(name)


def get_dataset(name: str) -> Dataset:
    """The adapter called ``name`` (its name, ``argoverse1``, or alias, ``av1``); else a user error."""
    dataset = _BY_NAME.get(_ALIASES.get(name, name))
    if dataset is None:
        choices = ", ".join(f"{n} ({d.alias})" for n, d in _BY_NAME.items())
        raise AdmbenchError(f"unknown dataset {name!r} (expected one of {choices})")
    return dataset


def raw_dataset(path: Path) -> Dataset:
    """The dataset whose raw layout ``path`` has; the default dataset (Argoverse 1, whose reader names
    what is wrong with a path it cannot read) when none recognises it."""
    for dataset in _BY_NAME.values():
        if dataset.recognises(path):
            return dataset
    return _BY_NAME[DEFAULT]


def dataset_names() -> tuple[str, ...]:
    """Every registered dataset's name, in registration order."""
    return tuple(_BY_NAME)


for _cls in BUILTIN:
    _BY_NAME[_cls.spec.name] = _cls()
    _ALIASES[_cls.alias] = _cls.spec.name
