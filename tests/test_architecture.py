"""The layout keeps the data flow of docs/architecture.md: every import runs down the flow, no room
outgrows a quarter of the code, and each cross-cutting concept has one definition.

The imports are read with ``ast`` (module-level and function-level alike, ``TYPE_CHECKING`` blocks
included), so a lazy import against the flow is caught as well as an eager one. The "one
definition" checks search the source text, as ``git grep`` would, and name the offending lines.
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "admbench"

# The flow, upstream first: a room may import itself and any room of a lower rank, nothing else.
# Rooms that share a rank are siblings and do not import each other.
FLOW: list[tuple[str, ...]] = [
    ("__init__", "errors"),
    ("core",),
    ("scene",),
    ("maps",),
    ("datasets",),
    ("shards",),
    ("convert",),
    ("data",),
    ("models",),
    ("inference",),
    ("metrics",),
    ("training",),
    ("evaluation",),
    ("reports", "submission", "render"),
    ("bench",),
    ("pipeline",),
    ("commands",),
    ("cli", "train"),
    ("__main__",),
]
# Imports against the flow that another task is removing: file -> (imported module, why). The test
# fails once such an import is gone, so this list cannot go stale.
KNOWN_EXCEPTIONS: dict[str, tuple[str, str]] = {}
RANK = {room: i for i, rooms in enumerate(FLOW) for room in rooms}
MAX_SHARE = 0.25  # no room may hold more than this share of the package's lines


@functools.cache
def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


@functools.cache
def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def room_of(path: Path) -> str:
    """The room a file belongs to: its top-level folder, or its stem for a top-level module."""
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else Path(parts[0]).stem


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["admbench", *parts])


def _imports(source: str, package: str) -> list[tuple[int, str, list[str]]]:
    """``(line, imported module, names taken from it)`` for every import statement in ``source``, a
    module of ``package`` (against which relative imports are resolved); ``import a.b`` takes no names."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            found.append((node.lineno, module, [a.name for a in node.names]))
    return found


def imports_of(source: str, package: str) -> list[tuple[int, str, str]]:
    """``(line, imported module, its room)`` for every admbench import in ``source``, a module of
    ``package`` (against which relative imports are resolved)."""
    found = []
    for line, name, _ in _imports(source, package):
        parts = name.split(".")
        if parts[0] == "admbench":
            found.append((line, name, parts[1] if len(parts) > 1 else "__init__"))
    return found


def imported_rooms(path: Path) -> list[tuple[int, str, str]]:
    """:func:`imports_of` for one file of the package."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    return imports_of(path.read_text(), package)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (lazily or not): ``from pkg import sub`` counts as an
    import of the module ``pkg.sub`` where there is one, of ``pkg`` otherwise."""
    paths = {_module_name(p): p for p in _modules()}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for _, module, names in _imports(path.read_text(), package):
            subs = {f"{module}.{n}" for n in names if f"{module}.{n}" in paths}
            targets |= subs
            if module in paths and (not names or len(subs) < len(names)):
                targets.add(module)
        graph[name] = targets - {name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each strongly connected component of more than one module, as one cycle through its first
    module (``[a, b, ..., a]``): a circle of imports between files."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components: list[set[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for component in components:
        start = min(component)
        paths = {start: [start]}
        frontier = [start]
        while frontier:  # breadth first inside the component, back to its first module
            v = frontier.pop(0)
            for w in sorted(graph[v] & component):
                if w == start:
                    cycles.append([*paths[v], start])
                    frontier = []
                    break
                if w not in paths:
                    paths[w] = [*paths[v], w]
                    frontier.append(w)
    return sorted(cycles)


def flow_violations() -> tuple[list[str], set[str]]:
    """``(imports against the flow, KNOWN_EXCEPTIONS entries that were seen)``."""
    problems, excused = [], set()
    for path in _modules():
        room = room_of(path)
        rel = str(path.relative_to(PACKAGE.parent))
        assert room in RANK, f"{rel}: room {room!r} is not in the flow (add it to FLOW)"
        for line, name, target in imported_rooms(path):
            if target == room:
                continue
            if KNOWN_EXCEPTIONS.get(rel, ("",))[0] == name:
                excused.add(rel)
                continue
            if target not in RANK:
                problems.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {name}: unknown room")
            elif RANK[target] >= RANK[room]:
                problems.append(f"{path.relative_to(PACKAGE.parent)}:{line} ({room}) imports {name} ({target}): "
                                "against the flow" if RANK[target] > RANK[room] else
                                f"{path.relative_to(PACKAGE.parent)}:{line} ({room}) imports its sibling {name}")
    return problems, excused


def test_the_package_never_imports_the_developers_bench() -> None:
    """``benchmarks/`` (floor replay, side-by-side timing of checkouts) is not installed: no module of
    admbench may import it, lazily or not, and the package list leaves it out."""
    import tomllib

    stray = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            stray += [f"{path.relative_to(PACKAGE.parent)}:{node.lineno} imports {n}" for n in names
                      if n.split(".")[0] == "benchmarks"]
    assert not stray, "admbench imports the developers' bench:\n" + "\n".join(stray)
    assert (PACKAGE.parent / "benchmarks" / "__init__.py").is_file()
    found = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    assert found["include"] == ["admbench*"]


def test_the_checker_sees_relative_and_lazy_imports() -> None:
    """The import reader itself: lazy (function-level), relative and TYPE_CHECKING imports are found."""
    assert {room for _, _, room in imported_rooms(PACKAGE / "scene" / "contract.py")} == {"errors", "scene"}
    code = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from admbench.render import render\n"
            "def f():\n    from admbench.models.zoo import build_model\n\nfrom .frames import build_scene\n")
    got = sorted((name, room) for _, name, room in imports_of(code, "admbench.scene"))
    assert got == [("admbench.models.zoo", "models"), ("admbench.render", "render"), ("admbench.scene.frames", "scene")]


def test_every_import_runs_down_the_flow() -> None:
    problems, excused = flow_violations()
    assert not problems, "imports against docs/architecture.md's flow:\n" + "\n".join(problems)
    stale = sorted(set(KNOWN_EXCEPTIONS) - excused)
    assert not stale, f"KNOWN_EXCEPTIONS no longer needed (remove them): {stale}"


def test_no_circle_between_files() -> None:
    """No module imports, directly or through others, a module that imports it back (lazy imports
    included): each file can be read, tested and moved after the files it builds on."""
    cycles = import_cycles(import_graph())
    assert not cycles, "import cycles between files (move the shared definition to its own module):\n" + \
        "\n".join(" -> ".join(c) for c in cycles)


def test_the_cycle_checker_sees_a_circle() -> None:
    """The graph holds lazy imports and ``from package import module``; a circle is found and named."""
    graph = import_graph()
    assert "admbench.models.zoo" in graph["admbench.models.checkpoint"]  # lazy, from admbench.models import zoo
    scenes = graph["admbench.convert.scenes"]  # from admbench.convert import worker: the module
    assert "admbench.convert.worker" in scenes and "admbench.convert" not in scenes
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}) == [["a", "b", "c", "a"]]
    back = {**graph, "admbench.errors": {"admbench.models.zoo"}}  # the zoo imports errors
    [cycle] = import_cycles(back)
    assert cycle[0] == cycle[-1] and "admbench.errors" in cycle and "admbench.models.zoo" in cycle
    assert all(b in back[a] for a, b in zip(cycle, cycle[1:])), cycle


def test_the_pipeline_budget_measures_through_training() -> None:
    """The budget times a training step with ``training.throughput`` (what ``bench train`` reports too),
    not through the benchmarks: the pipeline's cost model does not depend on a benchmark's report."""
    rooms = {name for _, name, _ in imported_rooms(PACKAGE / "pipeline" / "budget.py")}
    assert "admbench.training.throughput" in rooms
    assert not [n for n in rooms if n.startswith("admbench.bench")], sorted(rooms)


def test_no_room_holds_more_than_a_quarter_of_the_code() -> None:
    lines: dict[str, int] = {}
    for path in _modules():
        lines[room_of(path)] = lines.get(room_of(path), 0) + len(path.read_text().splitlines())
    total = sum(lines.values())
    too_big = {room: f"{n / total:.0%}" for room, n in lines.items() if n > MAX_SHARE * total}
    assert not too_big, f"rooms over {MAX_SHARE:.0%} of {total} lines: {too_big}"


MAX_FILE_LINES = 450  # a module past this holds more than one idea: split it by idea


def test_no_file_is_over_the_line_cap() -> None:
    too_long = {str(p.relative_to(PACKAGE.parent)): n for p in _modules() if (n := len(_lines(p))) > MAX_FILE_LINES}
    assert not too_long, f"files over {MAX_FILE_LINES} lines (split them by idea): {too_long}"


# Comparisons of a dataset's name outside admbench/datasets/: downstream code asks the dataset's
# adapter (admbench.datasets.registry.get_dataset) instead; the few left are on-disk format facts.
DATASET_BRANCH = r'dataset ==|== "argoverse2"|== "argoverse1"'
MAX_DATASET_BRANCHES = 3


def test_downstream_code_asks_the_dataset_adapter() -> None:
    hits = _only_in(grep(DATASET_BRANCH, exclude_comments=False), "datasets/")
    assert len(hits) <= MAX_DATASET_BRANCHES, (
        f"{len(hits)} dataset-name comparisons outside admbench/datasets/ (at most {MAX_DATASET_BRANCHES}); "
        "ask the adapter instead:\n" + "\n".join(hits))


def test_the_dataset_rule_sees_a_comparison() -> None:
    """The pattern catches the branching it forbids (so the rule cannot pass on an empty search)."""
    rx = re.compile(DATASET_BRANCH)
    assert rx.search('if opts.dataset == "argoverse2":') and rx.search('av1 = name == "argoverse1"')
    assert not rx.search("if get_dataset(name).maps_in_scenes:")


def test_the_docs_name_every_room() -> None:
    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    rooms = {room_of(p) for p in _modules() if p.parent != PACKAGE} | {"errors", "render", "cli"}
    missing = sorted(r for r in rooms if f"`{r}" not in doc)
    assert not missing, f"docs/architecture.md does not describe: {missing}"


# --- one definition of each concept ----------------------------------------------------------------


def grep(pattern: str, *, exclude_comments: bool = True) -> list[str]:
    """``path:line: text`` for every line of the package matching the regular expression."""
    rx = re.compile(pattern)
    hits = []
    for path in _modules():
        for i, text in enumerate(_lines(path), 1):
            code = text.split("#", 1)[0] if exclude_comments else text
            if rx.search(code):
                hits.append(f"{path.relative_to(PACKAGE.parent)}:{i}: {text.strip()}")
    return hits


def _only_in(hits: list[str], *allowed: str) -> list[str]:
    """The hits outside ``allowed`` (files, or folders ending in ``/``)."""
    return [h for h in hits if not any(h.startswith(f"admbench/{a}" if a.endswith("/") else f"admbench/{a}:")
                                       for a in allowed)]


CONCEPTS = {
    # concept: (pattern, the files allowed to hold it)
    "rename into place (atomic write)": (r"os\.replace\(|os\.rename\(|\.rename\(|\btmp\w*\.replace\(",
                                         ("core/atomic.py",)),
    "fsync": (r"os\.fsync\(", ("core/atomic.py",)),
    "device resolver": (r"def resolve_device\b", ("core/device.py",)),
    "miss threshold": (r"\b2\.0\b.*(miss|MISS)|(miss|MISS)\w*\s*[:=][^=]*\b2\.0\b|MISS_THRESHOLD\w*\s*=",
                       ("metrics/argoverse1.py",)),
    "lane radius 50 m": (r"\b50\.0\b(?!\s*\*)", ("scene/contract.py", "datasets/synth/network.py")),
    "split aliases": (r"[\"'](forecasting_sample|test_obs)[\"']\s*:\s*[\"'](sample|test)[\"']", ("scene/splits.py",)),
    "history/horizon lengths": (r"^\s*(NUM_HISTORY|NUM_FUTURE|NUM_STEPS|HORIZON|OBS_STEPS)\s*=\s*\d"
                                r"|\bnum_(history|future)=\d", ("scene/contract.py", "scene/spec.py")),
    "model.predict outside inference": (r"\.predict\(", ("inference/", "models/")),
    "table names": (r"TABLE_NAMES\s*=|^\s*TABLES\s*[:=]|[\"'](accuracy|ablation)[\"'],\s*[\"']inference-time[\"']|"
                    r"[\"']inference-time[\"'],\s*[\"'](accuracy|ablation)[\"']", ("reports/__init__.py",)),
    "benchmark registry": (r"^\s*BENCHMARKS\s*[:=]", ("bench/__init__.py",)),
    "default seed": (r"(=|\(|,)\s*2022\b|[\"']2022[\"']", ("core/seeds.py",)),
    "reading an Argoverse 2 scenario folder": (r"(?<!def )\bread_av2_(scenario|map)\(",
                                               ("datasets/argoverse2/load.py", "maps/argoverse2_archive.py")),
}


@pytest.mark.parametrize("concept", list(CONCEPTS))
def test_one_definition(concept: str) -> None:
    pattern, allowed = CONCEPTS[concept]
    stray = _only_in(grep(pattern), *allowed)
    assert not stray, f"{concept}: defined outside {', '.join(allowed)}:\n" + "\n".join(stray)


def test_the_one_definitions_exist() -> None:
    """Each concept's home really defines it (so the checks above cannot pass on an empty search)."""
    from admbench.core.atomic import write_atomic
    from admbench.core.device import resolve_device
    from admbench.core.seeds import DEFAULT_SEED
    from admbench.inference.options import PredictOptions
    from admbench.metrics.argoverse1 import MISS_THRESHOLD
    from admbench.scene.contract import NUM_FUTURE, NUM_HISTORY, RADIUS
    from admbench.scene.splits import SPLIT_ALIASES
    from admbench.training.config import TrainConfig

    assert callable(write_atomic) and callable(resolve_device)
    assert (MISS_THRESHOLD, RADIUS, NUM_HISTORY, NUM_FUTURE) == (2.0, 50.0, 20, 30)
    assert SPLIT_ALIASES["test_obs"] == "test" and SPLIT_ALIASES["forecasting_sample"] == "sample"
    assert DEFAULT_SEED == PredictOptions().seed == TrainConfig().seed == 2022
    for concept, (pattern, allowed) in CONCEPTS.items():
        if concept in ("fsync", "model.predict outside inference"):
            continue
        assert grep(pattern), f"{concept}: the pattern finds nothing, not even its home ({allowed})"


def test_option_defaults_live_on_the_dataclasses() -> None:
    """The click layer restates no default, help text or choice of an options dataclass: each flag
    of convert, eval, submit, render and train is built from its field (train's are layered: no click
    default, the help states the dataclass's)."""
    import dataclasses

    import click

    from admbench.commands.convert import convert
    from admbench.commands.eval import eval_
    from admbench.commands.render import render
    from admbench.commands.submit import submit
    from admbench.commands.train import train
    from admbench.convert.convert import ConvertOptions
    from admbench.inference.options import PredictOptions
    from admbench.training.config import TrainConfig

    checked = 0
    for command, cls, layered in ((convert, ConvertOptions, False), (eval_, PredictOptions, False),
                                  (submit, PredictOptions, False), (render, PredictOptions, False),
                                  (train, TrainConfig, True)):
        params = {p.name: p for p in command.params if isinstance(p, click.Option)}
        for f in dataclasses.fields(cls):
            if f.name not in params:  # eval and convert expose every CLI field, the others a subset
                full = command in (eval_, convert)
                assert not (full and f.metadata.get("cli")), f"{cls.__name__}.{f.name} has no flag on {command.name}"
                continue
            param, checked = params[f.name], checked + 1
            want = ",".join(f.default) if isinstance(f.default, tuple) else f.default
            assert param.default == (None if layered else want), f"{command.name} {param.opts[0]}: {param.default!r}"
            assert param.help.startswith(f.metadata["help"]), f"{command.name} {param.opts[0]}: help restated"
            if "choices" in f.metadata:
                assert tuple(param.type.choices) == f.metadata["choices"]
    assert checked > 30
    stray = _only_in(grep(r"default=512\b|DEFAULT_SHARD_SIZE"), "convert/options.py",
                     "convert/convert.py")  # defined in options, re-exported by the public face
    assert not stray, "the shard size's default is restated:\n" + "\n".join(stray)


def test_library_errors_name_the_field_and_the_cli_the_flag(tmp_path: Path) -> None:
    """``OptionError`` names the dataclass field; the command reports the flag the user typed."""
    from click.testing import CliRunner

    from admbench.cli import cli
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.errors import OptionError
    from admbench.inference.options import PredictOptions

    with pytest.raises(OptionError, match=r"^shard_size must be at least 1 \(got 0\)$"):
        convert([tmp_path], tmp_path, tmp_path / "out", ConvertOptions(shard_size=0))
    with pytest.raises(OptionError, match=r"^batch_size must be >= 1, got 0$"):
        PredictOptions(batch_size=0).check()
    runs = {
        "--shard-size must be at least 1 (got 0)": ["convert", "--root", str(tmp_path), "--maps", str(tmp_path),
                                                    "--out", str(tmp_path / "o"), "--shard-size", "0"],
        "--batch-size must be >= 1, got 0": ["eval", "--checkpoint", "cv", "--shards", str(tmp_path),
                                             "--device", "cpu", "--batch-size", "0"],
        "--partition must be in [0, 2) for 2 partition(s) (got 5)": [
            "convert", "--root", str(tmp_path), "--maps", str(tmp_path), "--out", str(tmp_path / "o"),
            "--num-partitions", "2", "--partition", "5"],
    }
    for message, args in runs.items():
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2 and res.output.strip().splitlines() == [f"admbench: error: {message}"], res.output
    assert not list((tmp_path).glob("o*")), "nothing may be written for a bad option"


def test_the_sampler_choices_are_the_models_samplers() -> None:
    """``--sampler``'s choices (inference.options.SAMPLERS, kept torch-free for the CLI) are exactly
    the names ``models.samplers.make_sampler`` knows plus the one-step student's, and every Sampler
    class is reachable by one of them, so a new sampler cannot be left out of the flags."""
    from admbench.inference.options import SAMPLERS
    from admbench.models import samplers
    from admbench.models.student import StudentConfig

    classes = {cls.name for cls in vars(samplers).values()
               if isinstance(cls, type) and issubclass(cls, samplers.Sampler) and cls is not samplers.Sampler
               and isinstance(getattr(cls, "name", None), str)}
    assert classes <= set(samplers.SAMPLER_NAMES)
    assert set(SAMPLERS) == set(samplers.SAMPLER_NAMES) | {StudentConfig().sampler}


def test_every_table_has_its_command_and_takes_the_options() -> None:
    """Each table of ``reports.TABLES`` is ``admbench table NAME`` and its builder takes ``opts`` (the
    flags every table shares), so a table cannot be listed without a command or a command lack one."""
    import importlib
    import inspect

    from admbench.commands.table import table
    from admbench.reports import TABLES

    assert set(table.commands) == set(TABLES), sorted(set(table.commands) ^ set(TABLES))
    for module, builder in TABLES.values():
        params = inspect.signature(getattr(importlib.import_module(module), builder)).parameters
        assert {"shards", "split", "opts"} <= set(params), f"{module}.{builder} takes {list(params)}"
