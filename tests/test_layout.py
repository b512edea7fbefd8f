"""The packages' rooms (docs/design.md, "Packages"): who may import whom, no import circle,
no private module of another package, no file too long to read — checked on the code
itself, every import (those inside functions too) read from its syntax tree."""

import ast
from pathlib import Path

import pytest

from tests.conftest import REPO

#: The packages in the stages' order: each may import those before it, none after it.
PACKAGES = ("physrig", "tracking", "rig", "render", "export", "pipeline")
ALLOWED = {p: set(PACKAGES[:k]) for k, p in enumerate(PACKAGES)}
MAX_LINES = 450


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[int, str]]:
    """The product modules ``name`` imports, with the line: ``from a import b`` names the
    module ``a.b`` when there is one, else ``a``; relative imports resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:  # a module of a package we do not check: its package
                target = target.rpartition(".")[0]
            if target:
                found.append((node.lineno, target))
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_the_layout_is_what_the_test_reads():
    """Guard the guard: the walk sees the modules and the imports it is meant to judge."""
    assert {"rig._files", "export._pc2", "pipeline._animate", "physrig.io"} <= set(MODULES)
    assert (GRAPH["rig._files"] and {t for _, t in GRAPH["rig._files"]} >= {"rig._gltf", "rig._npz", "physrig.io"})
    assert ("export._glb" in {t for _, t in GRAPH["export"]})


def test_no_product_module_imports_another_packages_private_module():
    bad = []
    for name, imports in GRAPH.items():
        own = name.split(".")[0]
        for line, target in imports:
            if target.split(".")[0] != own and any(p.startswith("_") for p in target.split(".")[1:]):
                bad.append(f"{MODULES[name].relative_to(REPO)}:{line} imports {target}")
    assert not bad, "\n".join(bad)


def test_each_package_imports_only_the_packages_before_it():
    bad = []
    for name, imports in GRAPH.items():
        own = name.split(".")[0]
        for line, target in imports:
            other = target.split(".")[0]
            if other != own and other not in ALLOWED[own]:
                bad.append(f"{MODULES[name].relative_to(REPO)}:{line}: {own} imports {other}")
    assert not bad, "\n".join(bad)


def test_no_import_circle():
    """No module reaches itself through its imports (a package counts as its
    ``__init__``, so a module importing its own package through it is a circle)."""
    edges = {name: sorted({t for _, t in imports if t != name}) for name, imports in GRAPH.items()}
    state, stack, circles = {}, [], []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in edges[node]:
            if state.get(nxt) == "open":
                circles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node)
    assert not circles, "\n".join(circles)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_product_file_is_over_the_limit(name):
    lines = len(MODULES[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{MODULES[name].relative_to(REPO)} has {lines} lines; split it by concern"


def test_the_command_help_names_the_paper_not_the_seed():
    """``physrig --help`` and every subcommand's: the paper is called by its title."""
    from pipeline._parser import build_parser

    parser = build_parser()
    texts = {"physrig": parser.format_help()}
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for command, subparser in sub.choices.items():
        texts[command] = subparser.format_help()
    assert len(texts) >= 11
    bad = [command for command, text in texts.items() if "seed" in text.lower()]
    assert not bad, f"'seed' in the help of {bad}"
    assert "Physical based Rigging" in texts["animate"]
