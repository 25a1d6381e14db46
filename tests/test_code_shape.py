"""The code's shape as docs/architecture.md promises it: no function over 60 lines of code (its
docstring aside), no module outside ``enoto/agents/`` importing a specific learner (they speak to
the registry), no import cycle through the learners."""

import ast
from pathlib import Path

import enoto

PACKAGE = Path(enoto.__file__).parent


def _modules():
    return [(p, ast.parse(p.read_text())) for p in sorted(PACKAGE.rglob("*.py"))]


def _code_lines(n) -> int:
    """A function's lines from its first statement after the docstring to its end."""
    body = n.body
    has_doc = (
        isinstance(body[0], ast.Expr)
        and isinstance(body[0].value, ast.Constant)
        and isinstance(body[0].value.value, str)
    )
    start = body[1].lineno if has_doc and len(body) > 1 else body[0].lineno
    return n.end_lineno - start + 1


def test_no_function_is_longer_than_60_lines():
    long = [
        f"{p.relative_to(PACKAGE)}:{n.name} ({_code_lines(n)})"
        for p, tree in _modules()
        for n in ast.walk(tree)
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and _code_lines(n) > 60
    ]
    assert not long


def _imported_agents_modules(tree) -> set[str]:
    """The modules of ``enoto.agents`` a file imports, in any of the import forms."""
    names = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.module == "enoto.agents":
            names |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom) and (n.module or "").startswith("enoto.agents."):
            names.add(n.module.split(".")[2])
        elif isinstance(n, ast.Import):
            names |= {a.name.split(".")[2] for a in n.names if a.name.startswith("enoto.agents.")}
    return names


def _imported_learners(tree) -> set[str]:
    return _imported_agents_modules(tree) - {"learner", "base"}


def test_the_import_check_sees_every_import_form():
    forms = [
        "from enoto.agents import sacn",
        "from enoto.agents.sacn import update",
        "import enoto.agents.sacn",
        "import enoto.agents.sacn as s",
    ]
    assert all(_imported_learners(ast.parse(code)) == {"sacn"} for code in forms)
    assert _imported_learners(ast.parse("from enoto.agents import base, learner")) == set()


def test_no_module_outside_the_agents_package_imports_a_learner():
    importers = {
        str(p.relative_to(PACKAGE)): _imported_learners(tree) for p, tree in _modules() if p.parent.name != "agents"
    }
    assert {p: names for p, names in importers.items() if names} == {}


def test_learner_files_import_the_base_never_the_registry():
    for p in sorted((PACKAGE / "agents").glob("*.py")):
        if p.name in ("learner.py", "base.py", "__init__.py"):
            continue
        assert "learner" not in _imported_agents_modules(ast.parse(p.read_text())), p.name


SHARED_FIELDS = {
    "num_critics": int,
    "hidden_dims": tuple[int, ...],
    "actor_lr": float,
    "critic_lr": float,
    "batch_size": int,
}
"""Settings every learner has: one name and one type everywhere (each learner's default is its source's)."""


def test_every_learner_config_has_the_shared_fields_under_one_name_and_type():
    import dataclasses
    import typing

    from enoto.agents import learner as learners
    from enoto.agents.base import ConfigBase

    found = learners.all_learners()
    assert {"sacn", "iql", "awac", "pex", "br", "lapo"} <= set(found)
    base = {f.name: f.default for f in dataclasses.fields(ConfigBase)}
    for name, learner in found.items():
        config = learner.config_type
        assert issubclass(config, ConfigBase), name
        hints = typing.get_type_hints(config)
        assert {f: hints.get(f) for f in SHARED_FIELDS} == SHARED_FIELDS, name
        # γ, τ and the compute dtype keep ConfigBase's one default (presets and methods set them)
        assert {f.name: f.default for f in dataclasses.fields(config) if f.name in base} == base, name


def test_every_config_field_has_a_docstring():
    missing = []
    for p, tree in _modules():
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name.endswith("Config")):
            body = cls.body
            for i, node in enumerate(body):
                if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                    after = body[i + 1] if i + 1 < len(body) else None
                    if not (
                        isinstance(after, ast.Expr)
                        and isinstance(after.value, ast.Constant)
                        and isinstance(after.value.value, str)
                    ):
                        missing.append(f"{p.relative_to(PACKAGE)}:{cls.name}.{node.target.id}")
    assert not missing


LAYERS = (
    ("errors", "choices", "machine"),
    ("envs", "ensemble"),
    ("data",),
    ("replay",),
    ("agents",),
    ("run",),
    ("views", "generation", "zoo", "bench"),
    ("sweep", "api"),
    ("cli", "__main__"),
)
"""docs/architecture.md's layers, bottom to top, by the part of ``enoto`` a module sits in (its
sub-package, or the module itself at the top level)."""


def _part(module: str) -> str:
    """'enoto.run.training' -> 'run'; 'enoto' (the package's face) -> '__init__'."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    names = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(names)


def _imports(path: Path, tree) -> set[str]:
    """Every enoto module a file imports, at the top or inside a function, TYPE_CHECKING included
    (``from enoto.x import y`` counts ``enoto.x.y`` where y is a module, else ``enoto.x``)."""
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    found = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            found |= {a.name for a in n.names if a.name.split(".")[0] == "enoto"}
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - n.level + 1] + ([base] if base else []))
            if base.split(".")[0] != "enoto":
                continue
            for a in n.names:
                sub = f"{base}.{a.name}"
                found.add(sub if (PACKAGE.parent / sub.replace(".", "/")).with_suffix(".py").exists() else base)
    return found - {"enoto"}


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p, tree) for p, tree in _modules()}


def _cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle of ``graph`` (module -> modules it imports), or [] when there is none."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str]:
        state[m], _ = 1, stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state and (found := visit(n)):
                return found
        state[m], _ = 2, stack.pop()
        return []

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return []


def test_the_import_graph_sees_function_level_and_type_checking_imports_and_finds_cycles():
    code = (
        "from typing import TYPE_CHECKING\n"
        "def f():\n    from enoto.run import training\n"
        "if TYPE_CHECKING:\n    from enoto.run.config import RunConfig\n"
        "from enoto import errors as e\n"
    )
    found = _imports(PACKAGE / "agents" / "x.py", ast.parse(code))
    assert found == {"enoto.run.training", "enoto.run.config", "enoto.errors"}
    assert _cycle({"enoto.a": {"enoto.b"}, "enoto.b": {"enoto.c"}, "enoto.c": {"enoto.a"}}) == [
        "enoto.a",
        "enoto.b",
        "enoto.c",
        "enoto.a",
    ]
    assert _cycle({"enoto.a": {"enoto.b"}, "enoto.b": set()}) == []


def test_no_import_cycle_between_modules_even_inside_functions():
    graph = _graph()
    # the package's face names its lazy attributes (enoto.Agent, enoto.data) without a cycle
    graph["enoto"] = set()
    assert _cycle(graph) == []


def test_every_module_imports_only_its_own_layer_and_those_below():
    rank = {part: i for i, layer in enumerate(LAYERS) for part in layer}
    parts = {_part(m) for m in _graph()} - {"__init__"}
    assert parts <= set(rank), f"parts with no layer in LAYERS: {sorted(parts - set(rank))}"
    upward = sorted(
        f"{m} -> {n}"
        for m, imported in _graph().items()
        if m != "enoto"
        for n in imported
        if rank.get(_part(n), -1) > rank[_part(m)]
    )
    assert upward == []
