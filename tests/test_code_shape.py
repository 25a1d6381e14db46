"""The code's shape as docs/architecture.md promises it: no function over 60 lines, no module
outside ``enoto/agents/`` importing a specific learner (they speak to the registry), no import
cycle through the learners."""

import ast
from pathlib import Path

import enoto

PACKAGE = Path(enoto.__file__).parent


def _modules():
    return [(p, ast.parse(p.read_text())) for p in sorted(PACKAGE.rglob("*.py"))]


def test_no_function_is_longer_than_60_lines():
    long = [f"{p.relative_to(PACKAGE)}:{n.name} ({n.end_lineno - n.lineno + 1})" for p, tree in _modules()
            for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > 60]
    assert not long


def _imported_learners(tree) -> set[str]:
    names = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.module == "enoto.agents":
            names |= {a.name for a in n.names} - {"learner", "base"}
        elif isinstance(n, ast.ImportFrom) and (n.module or "").startswith("enoto.agents."):
            names.add(n.module.split(".")[2])
    return names - {"learner", "base"}


def test_no_module_outside_the_agents_package_imports_a_learner():
    importers = {str(p.relative_to(PACKAGE)): _imported_learners(tree) for p, tree in _modules()
                 if p.parent.name != "agents"}
    assert {p: names for p, names in importers.items() if names} == {}


def test_learner_files_import_the_base_never_the_registry():
    for p in sorted((PACKAGE / "agents").glob("*.py")):
        if p.name in ("learner.py", "base.py", "__init__.py"):
            continue
        tree = ast.parse(p.read_text())
        imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module == "enoto.agents"
                    for a in n.names}
        assert "learner" not in imported, p.name


SHARED_FIELDS = {"discount": "float", "tau": "float", "num_critics": "int", "hidden_dims": "tuple[int, ...]",
                 "actor_lr": "float", "critic_lr": "float", "batch_size": "int"}
"""Settings every learner has: one name and one type everywhere (each learner's default is its source's)."""


def test_every_learner_config_has_the_shared_fields_under_one_name_and_type():
    import dataclasses

    from enoto.agents import learner as learners

    found = learners.all_learners()
    assert {"sacn", "iql", "awac", "pex", "br", "lapo"} <= set(found)
    for name, learner in found.items():
        types = {f.name: str(f.type) for f in dataclasses.fields(learner.config_type)}
        assert {f: types.get(f) for f in SHARED_FIELDS} == SHARED_FIELDS, name


def test_every_config_field_has_a_docstring():
    missing = []
    for p, tree in _modules():
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name.endswith("Config")):
            body = cls.body
            for i, node in enumerate(body):
                if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                    after = body[i + 1] if i + 1 < len(body) else None
                    if not (isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                            and isinstance(after.value.value, str)):
                        missing.append(f"{p.relative_to(PACKAGE)}:{cls.name}.{node.target.id}")
    assert not missing
