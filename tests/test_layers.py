"""The import graph follows the layer order written in docs/architecture.md.

Every module of every package is parsed (not imported): an ``import`` of a
project package must point to a lower layer (or the module's own package).
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARCHITECTURE = ROOT / "docs" / "architecture.md"
RENDER_ONLY = {"mitsuba", "drjit"}  # third-party packages only renderer/ may import


def read_layers(path: Path = ARCHITECTURE) -> dict[str, int]:
    """``{package: layer}`` from the table between ``<!-- layers`` and ``<!-- /layers -->``."""
    text = path.read_text()
    block = re.search(r"<!-- layers.*?-->(.*?)<!-- /layers -->", text, re.S)
    assert block, f"{path}: no '<!-- layers -->' table"
    layers = {}
    for m in re.finditer(r"^\|\s*(\d+)\s*\|([^|]+)\|\s*$", block.group(1), re.M):
        for pkg in m.group(2).split(","):
            layers[pkg.strip()] = int(m.group(1))
    return layers


def imported_modules(path: Path):
    """``(line, module)`` of every absolute import in a file (inside functions too)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module


def violations(layers: dict[str, int], root: Path = ROOT) -> list[str]:
    """One line per import that breaks the order (``file:line: imports mod (why)``)."""
    bad = []
    for pkg, level in layers.items():
        for f in sorted((root / pkg).rglob("*.py")):
            for line, mod in imported_modules(f):
                top = mod.split(".")[0]
                where = f"{f.relative_to(root)}:{line}: imports {mod}"
                if top in RENDER_ONLY and pkg != "renderer":
                    bad.append(f"{where} (only renderer/ imports {top})")
                if top == pkg or top not in layers:
                    continue
                if top == "bsl":
                    bad.append(f"{where} (no package imports bsl)")
                elif layers[top] >= level:
                    bad.append(f"{where} (layer {layers[top]} from layer {level})")
    return bad


def test_layer_table_names_every_package():
    layers = read_layers()
    pyproject = (ROOT / "pyproject.toml").read_text()
    packages = re.search(r"^packages\s*=\s*\[(.*?)\]", pyproject, re.M | re.S).group(1)
    listed = {p.strip().strip('"\'') for p in packages.split(",") if p.strip()}
    assert listed == set(layers), f"pyproject packages {sorted(listed)} vs docs/architecture.md {sorted(layers)}"
    assert layers["bsl_base"] == 0 and layers["bsl"] == max(layers.values())


def test_imports_point_down():
    bad = violations(read_layers())
    assert not bad, "upward or sideways imports:\n" + "\n".join(bad)


def test_checker_catches_an_upward_import(tmp_path):
    for pkg, body in {"low": "def f():\n    from high.x import y\n", "high": "import low\n",
                      "side": "import mitsuba as mi\nimport bsl.cli\n", "bsl": ""}.items():
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text(body)
    bad = violations({"low": 0, "high": 1, "side": 1, "bsl": 2}, tmp_path)
    assert len(bad) == 3, bad
    assert "low/__init__.py:2: imports high.x (layer 1 from layer 0)" in bad
    assert any("only renderer/ imports mitsuba" in b for b in bad)
    assert any("no package imports bsl" in b for b in bad)


def test_the_real_table_refuses_upward_and_sideways_imports(tmp_path):
    """The table of docs/architecture.md itself: peers of one layer (bsl_dataset / bsl_sensors, renderer /
    calib) may not import each other, and no package imports a higher one (bsl_sensors -> renderer,
    nav -> bsl_export, bsl_studies -> bsl); imports down the table pass."""
    layers = read_layers()
    bodies = {"bsl_dataset": "import bsl_sensors.imu\nimport recon.tum\n",
              "bsl_sensors": "from renderer.groundtruth import SceneRaycaster\nfrom bsl_base.rng import as_generator\n",
              "calib": "import renderer.sequence\nfrom bsl_dataset.reader import open_dataset\n",
              "nav": "import bsl_export.rosbag\n", "bsl_studies": "import bsl.cli\nimport nav.closed_loop\n"}
    for pkg, body in bodies.items():
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text(body)
    bad = violations(layers, tmp_path)
    assert sorted(bad) == sorted([
        "bsl_dataset/__init__.py:1: imports bsl_sensors.imu (layer 3 from layer 3)",
        "bsl_sensors/__init__.py:1: imports renderer.groundtruth (layer 4 from layer 3)",
        "calib/__init__.py:1: imports renderer.sequence (layer 4 from layer 4)",
        "nav/__init__.py:1: imports bsl_export.rosbag (layer 6 from layer 5)",
        "bsl_studies/__init__.py:1: imports bsl.cli (no package imports bsl)"]), bad


def test_base_utilities_have_one_door():
    """``atomic_write_bytes``, ``as_generator`` and ``BslError`` are imported from ``base`` only (no re-export
    elsewhere serves as a second door)."""
    homes = {"atomic_write_bytes": "bsl_base.atomic", "as_generator": "bsl_base.rng", "BslError": "bsl_base.errors"}
    bad = []
    for pkg in read_layers():
        for f in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(f.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module:
                    for alias in node.names:
                        if alias.name in homes and node.module != homes[alias.name]:
                            bad.append(f"{f.relative_to(ROOT)}:{node.lineno}: {alias.name} from {node.module}")
    assert not bad, "\n".join(bad)
