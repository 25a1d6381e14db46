import re
from pathlib import Path


def test_readme_python_example_runs(tmp_path, monkeypatch):
    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = re.search(r"## Python API\n\n```python\n(.*?)```", text, re.S).group(1)
    block = block.replace("/tmp/enoto-agent.ckpt", str(tmp_path / "agent.ckpt"))
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["action"].shape == (3,)
    assert scope["online_result"]["normalized_score"] is not None
    assert (tmp_path / "agent.ckpt").exists()


def test_relative_links_in_the_docs_point_to_files():
    root = Path(__file__).parents[1]
    broken = []
    for doc in [root / "README.md", *sorted((root / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)\)", doc.read_text()):
            if "://" not in target and not (doc.parent / target).exists():
                broken.append(f"{doc.relative_to(root)} -> {target}")
    assert not broken, broken
