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


# ----------------------------------------------------------------------------- circles and second doors
KNOWN_CIRCLES: set[frozenset] = set()
"""Circles between files tolerated for now; the test fails on any other one."""


def module_files(packages, root: Path = ROOT) -> dict[str, Path]:
    """``{dotted module name: file}`` of every module of ``packages``."""
    out = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def import_graph(files: dict[str, Path]) -> dict[str, set[str]]:
    """``{module: modules it imports}`` among ``files`` (imports inside functions too).

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``."""
    graph = {m: set() for m in files}
    for m, f in files.items():
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                graph[m].update(a.name for a in node.names if a.name in files)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in files:
                for a in node.names:
                    graph[m].add(f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in files else node.module)
    graph = {m: deps - {m} for m, deps in graph.items()}
    return graph


def circles(graph: dict[str, set[str]]) -> list[frozenset]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(frozenset(comp))
    return out


def _top_level_bindings(tree: ast.Module) -> tuple[set[str], dict[str, str]]:
    """(names a module defines, ``{name: module}`` of the names it imports) at module level."""
    defined, imported = set(), {}
    for stmt in tree.body:
        for node in ast.walk(stmt) if isinstance(stmt, (ast.If, ast.Try)) else [stmt]:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                defined.add(node.name)
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                    defined.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
            elif isinstance(node, ast.Import):
                for a in node.names:
                    imported[(a.asname or a.name).split(".")[0]] = a.name
            elif isinstance(node, ast.ImportFrom) and node.module:
                for a in node.names:
                    imported[a.asname or a.name] = node.module
    return defined, imported


def second_doors(files: dict[str, Path], importers: list[Path], root: Path = ROOT) -> list[str]:
    """One line per ``from M import n`` (in ``importers``) where ``M`` does not define ``n``: ``n`` is a
    project name ``M`` only imports (a re-export), or one ``M`` does not bind at all (a ``__getattr__`` door)."""
    bindings = {m: _top_level_bindings(ast.parse(f.read_text())) for m, f in files.items()}
    projects = {m.split(".")[0] for m in files}
    bad = []
    for f in importers:
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in files):
                continue
            defined, imported = bindings[node.module]
            for a in node.names:
                if a.name == "*" or f"{node.module}.{a.name}" in files or a.name in defined:
                    continue
                where = f"{f.relative_to(root)}:{node.lineno}: {a.name} from {node.module}"
                if a.name not in imported:
                    bad.append(f"{where} (not bound there: only a module __getattr__ could serve it)")
                elif imported[a.name].split(".")[0] in projects:
                    bad.append(f"{where} (re-exported: import it from {imported[a.name]})")
    return bad


def module_getattrs(files: dict[str, Path], root: Path = ROOT) -> list[str]:
    """Modules with a module-level ``__getattr__`` (names reachable only through it)."""
    return [f"{f.relative_to(root)}:{node.lineno}: module-level __getattr__" for f in files.values()
            for node in ast.parse(f.read_text()).body
            if isinstance(node, ast.FunctionDef) and node.name == "__getattr__"]


KNOWN_SECOND_DOORS: set[str] = set()
"""Second import paths tolerated for now ('FILE: NAME from MODULE'); the test fails on any other one."""


def test_no_circles_between_files():
    found = set(circles(import_graph(module_files(read_layers()))))
    new = [sorted(c) for c in found - KNOWN_CIRCLES]
    assert not new, f"files that import each other (directly or round a loop): {new}"


def test_no_module_getattr():
    bad = module_getattrs(module_files(read_layers()))
    assert not bad, "names reachable only through __getattr__ (import them from where they are defined):\n" + \
        "\n".join(bad)


def test_one_import_path_per_name():
    """Library code, tests and benchmarks import each project name from the module that defines it."""
    files = module_files(read_layers())
    importers = list(files.values()) + sorted((ROOT / "tests").rglob("*.py"))
    bad = [b for b in second_doors(files, importers)
           if re.sub(r":\d+:", ":", b.split(" (")[0]) not in KNOWN_SECOND_DOORS]
    assert not bad, "second import paths:\n" + "\n".join(bad)


def test_checkers_catch_circles_and_second_doors(tmp_path):
    """A planted circle (a -> b -> c -> a, one edge inside a function), a module ``__getattr__`` shim and a
    re-export are each found; a plain import down a chain is not."""
    bodies = {"p/__init__.py": "", "p/a.py": "from p.b import f\ndef g():\n    return f()\n",
              "p/b.py": "import p.c\ndef f():\n    return p.c.h()\n",
              "p/c.py": "def h():\n    from p.a import g\n    return g\n",
              "p/d.py": "from p.a import g\ndef __getattr__(name):\n    import p.a\n    return getattr(p.a, name)\n",
              "p/e.py": "from p.d import g, missing\nfrom p.a import g as g2\n"}
    for rel, body in bodies.items():
        (tmp_path / rel).parent.mkdir(exist_ok=True)
        (tmp_path / rel).write_text(body)
    files = module_files(["p"], tmp_path)
    assert circles(import_graph(files)) == [frozenset({"p.a", "p.b", "p.c"})]
    assert module_getattrs(files, tmp_path) == ["p/d.py:2: module-level __getattr__"]
    assert second_doors(files, [tmp_path / "p/e.py"], tmp_path) == [
        "p/e.py:1: g from p.d (re-exported: import it from p.a)",
        "p/e.py:1: missing from p.d (not bound there: only a module __getattr__ could serve it)"]
