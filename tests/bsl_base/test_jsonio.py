"""bsl_base.jsonio: every JSON the project writes parses with a strict reader (no NaN / Infinity)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bsl_base.jsonio import dumps_strict


def _strict_loads(text):
    def bad(token):
        raise ValueError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=bad)


def test_non_finite_values_are_null_and_numpy_is_plain():
    obj = {"a": float("nan"), "b": [1.0, float("inf"), -np.inf], "c": np.float32(np.nan), "d": np.arange(3),
           "e": np.array([[0.5, np.nan]]), "f": (np.int64(7), np.bool_(True)), 3: Path("x/y"), "g": None}
    text = dumps_strict(obj, indent=1)
    back = _strict_loads(text)
    assert back == {"a": None, "b": [1.0, None, None], "c": None, "d": [0, 1, 2], "e": [[0.5, None]],
                    "f": [7, True], "3": "x/y", "g": None}
    with pytest.raises(ValueError):
        _strict_loads(json.dumps({"a": math.nan}))  # what the writers produced before


def test_unknown_objects_still_fail_loudly():
    with pytest.raises(TypeError):
        dumps_strict({"a": object()})


def test_every_json_writer_in_the_project_is_strict():
    """Static check: each json.dump / json.dumps call in the packages passes allow_nan=False (or goes
    through bsl_base.jsonio.dumps_strict); a dumps whose text is parsed straight back (json.loads) is exempt."""
    import ast

    root = Path(__file__).resolve().parents[2]
    loose = []
    for pkg in ("bsl_base", "scenes", "recon", "bsl_dataset", "bsl_sensors", "renderer", "calib", "eval", "nav",
                "bsl_export", "bsl_studies", "bsl"):
        for path in sorted((root / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            exempt = {id(a) for node in ast.walk(tree) if isinstance(node, ast.Call)
                      and isinstance(node.func, ast.Attribute) and node.func.attr == "loads" for a in node.args}
            for node in ast.walk(tree):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr in ("dump", "dumps") and isinstance(node.func.value, ast.Name)
                        and node.func.value.id == "json" and id(node) not in exempt):
                    strict = any(k.arg == "allow_nan" and isinstance(k.value, ast.Constant) and k.value.value is False
                                 for k in node.keywords)
                    if not strict:
                        loose.append(f"{path.relative_to(root)}:{node.lineno}")
    assert not loose, "json.dump(s) without allow_nan=False: " + ", ".join(loose)


def test_write_json_strict_is_dumps_strict_written_atomically(tmp_path):
    from bsl_base.jsonio import dumps_strict, write_json_strict

    obj = {"b": float("nan"), "a": np.float32(0.5), "c": (1, 2)}
    p = write_json_strict(str(tmp_path / "x.json"), obj, indent=2)
    assert p == tmp_path / "x.json" and p.read_bytes() == (dumps_strict(obj, indent=2) + "\n").encode()
    write_json_strict(p, obj, indent=1, sort_keys=True, newline=False)
    assert p.read_bytes() == dumps_strict(obj, indent=1, sort_keys=True).encode()
    assert [q.name for q in tmp_path.iterdir()] == ["x.json"]  # no temporary file left
