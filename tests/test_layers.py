"""The package's layers: each imports only the layers before it (docs/architecture.md), and nothing that runs
a scenario imports the build."""

from __future__ import annotations

import ast

from shovelsim.paths import SOURCES

ORDER = ["paths", "errors", "files", "machine", "plants", "codegen", "sim", "studies", "qa", "cli"]
PACKAGE = SOURCES / "shovelsim"


def imports():
    """(importing module's layer, module, imported module) for every shovelsim import, at any depth."""
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts[0] in ("__init__", "__main__"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("shovelsim"):
                yield parts[0], ".".join(parts), node.module


def test_every_module_belongs_to_a_layer():
    assert {layer for layer, _, _ in imports()} <= set(ORDER)


def test_a_layer_imports_only_the_layers_before_it():
    upward = [(module, target) for layer, module, target in imports()
              if "." in target and ORDER.index(target.split(".")[1]) > ORDER.index(layer)]
    assert upward == []


def test_nothing_that_runs_a_scenario_imports_the_build():
    running = [(module, target) for layer, module, target in imports()
               if layer in ("machine", "plants", "sim", "studies") and target.startswith("shovelsim.codegen.build")]
    assert running == []


def test_the_architecture_doc_lists_the_layers_in_order_and_each_module_where_it_is():
    """docs/architecture.md's layer list: one bullet per layer, in ORDER; every module it names in a layer's bullet
    exists in that layer (so the doc cannot drift from the code unseen)."""
    import re
    doc = (SOURCES.parent / "docs" / "architecture.md").read_text()
    section = doc.split("## Python side (`sources/shovelsim/`), by layer", 1)[1].split("\n## ", 1)[0]
    bullets = re.findall(r"^- `([\w./]+)`(.*?)(?=^- |\Z)", section, flags=re.M | re.S)
    assert [name.rstrip("/").removesuffix(".py") for name, _ in bullets] == ORDER
    for name, text in bullets:
        if name.endswith("/"):
            for module in re.findall(r"`([\w]+\.py)`", text):
                assert (PACKAGE / name / module).is_file(), f"{name}{module}"
