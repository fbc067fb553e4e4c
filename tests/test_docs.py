"""The docs name what exists: docs/api.md's public imports import, docs/architecture.md's package table names
modules and names that exist, every file its recipes name is there, and every ``bsl X Y`` that docs/cli.md
names is a command (``bsl X Y --help`` exits 0) and every command and option of the parser is on that page."""
from __future__ import annotations

import argparse
import importlib
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api.md"
CLI = ROOT / "docs" / "cli.md"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
RECIPES = ("a water preset", "a camera model", "a navigation sensor", "a fusion estimator",
           "a calibration procedure", "a study")


def _ticked(text: str) -> list[str]:
    return re.findall(r"`([^`]+)`", text)


def _split_top(text: str, sep: str) -> list[str]:
    """``text`` split at ``sep`` outside parentheses."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += (ch == "(") - (ch == ")")
        if ch == sep and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    return parts + [cur]


def public_api(path: Path = API) -> list[tuple[str, str]]:
    """``(module, name)`` of docs/api.md's "Public API" table: a row names modules (``a``, ``b``) and,
    ``;``-separated, one group of names per module (or one group for one module); parenthesised asides are not
    names."""
    section = re.search(r"^## Public API.*?\n(.*?)(?=^## |\Z)", path.read_text(), re.S | re.M).group(1)
    pairs = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or cells[0] in ("module", "") or set(cells[0]) <= set("-"):
            continue
        modules = _ticked(cells[0])
        groups = [_ticked(re.sub(r"\([^)]*\)", "", g)) for g in _split_top(cells[1], ";")]
        assert len(groups) in (1, len(modules)), f"docs/api.md Public API row {line!r}: {len(modules)} modules, " \
            f"{len(groups)} name groups"
        if len(modules) > 1 and len(groups) == 1:
            raise AssertionError(f"docs/api.md Public API row {line!r}: one name group for several modules")
        for mod, names in zip(modules, groups):
            pairs += [(mod, n) for n in names]
    return pairs


def _missing(pairs) -> list[str]:
    bad = []
    for mod, name in pairs:
        try:
            m = importlib.import_module(mod)
        except ImportError as e:
            bad.append(f"{mod}: {e}")
            continue
        if name not in vars(m):
            bad.append(f"{mod}.{name} does not exist")
    return bad


def test_public_api_imports():
    pairs = public_api()
    assert len(pairs) > 50, pairs
    bad = _missing(pairs)
    assert not bad, "docs/api.md 'Public API' names that do not import:\n" + "\n".join(bad)


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """``{name: parser}`` of ``parser``'s subcommands (empty for a command without any)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings if o.startswith("--") and o != "--help"}


def cli_commands(path: Path = CLI) -> set[tuple[str, ...]]:
    """Every ``bsl X`` / ``bsl X Y`` named in docs/cli.md, ``Y`` only for a command that has subcommands
    (``bsl X Y|Z`` names both); ``bsl X`` of such a command alone is ``(X,)``."""
    from bsl.cli import build_parser

    groups = {name for name, p in _subcommands(build_parser()).items() if _subcommands(p)}
    found = set()
    for x, y in re.findall(r"(?<![\w/.-])bsl ([a-z][\w-]*)(?: ([a-z][\w|-]*))?", path.read_text()):
        if x in groups and y:
            found |= {(x, alt) for alt in y.split("|")}
        else:
            found.add((x,))
    return found


def _bsl_help(args: tuple[str, ...]) -> subprocess.CompletedProcess:
    script = Path(sys.executable).with_name("bsl")
    cmd = [str(script)] if script.exists() else [sys.executable, "-c", "import sys; from bsl.cli import main; "
                                                                       "sys.exit(main())"]
    return subprocess.run(cmd + [*args, "--help"], capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_every_command_docs_cli_names_exists():
    commands = cli_commands()
    assert ("calibrate", "dvl") in commands and ("render",) in commands, sorted(commands)
    bad = []
    for args in sorted(commands):
        r = _bsl_help(args)
        if r.returncode != 0:
            bad.append(f"bsl {' '.join(args)} --help: exit {r.returncode}: {r.stderr.strip()[-200:]}")
    assert not bad, "docs/cli.md names commands that bsl does not accept:\n" + "\n".join(bad)


def test_docs_cli_names_every_command_and_option():
    from bsl.cli import build_parser

    text, named, missing = CLI.read_text(), cli_commands(), []
    for x, px in _subcommands(build_parser()).items():
        subs = _subcommands(px) or {None: px}
        for y, p in subs.items():
            key = (x,) if y is None else (x, y)
            if key not in named:
                missing.append(f"bsl {' '.join(key)}")
            missing += [f"bsl {' '.join(key)} {o}" for o in sorted(_options(p))
                    if not re.search(re.escape(o) + r"(?![\w-])", text)]
    assert not missing, "docs/cli.md does not name:\n" + "\n".join(missing)


def architecture_package_names(path: Path = ARCHITECTURE) -> list[tuple[str, str]]:
    """``(module, name)`` for each ```mod.Name``` in a row of the "What each package holds" table whose
    ``mod`` is a module of the row's package."""
    section = re.search(r"^## What each package holds\n(.*?)(?=^## |\Z)", path.read_text(), re.S | re.M).group(1)
    pairs = []
    for m in re.finditer(r"^\| `(\w+)/` \| (.*) \|$", section, re.M):
        pkg, cell = m.groups()
        for tok in _ticked(cell):
            head, _, name = tok.partition(".")
            if name and re.fullmatch(r"\w+", name) and (ROOT / pkg / f"{head}.py").exists():
                pairs.append((f"{pkg}.{head}", name))
    return pairs


def test_architecture_package_table_names_exist():
    pairs = architecture_package_names()
    assert ("bsl_base.errors", "BslError") in pairs, pairs
    bad = _missing(pairs)
    assert not bad, "docs/architecture.md names that do not import:\n" + "\n".join(bad)


def recipes(path: Path = ARCHITECTURE) -> dict[str, str]:
    """``{recipe title: its text}`` between ``<!-- recipes`` and ``<!-- /recipes -->``."""
    block = re.search(r"<!-- recipes.*?-->(.*?)<!-- /recipes -->", path.read_text(), re.S).group(1)
    return {m.group(1): m.group(2) for m in re.finditer(r"^- \*\*(.+?)\*\*:(.*?)(?=^- \*\*|\Z)", block, re.S | re.M)}


def test_every_recipe_is_there_and_names_files():
    found = recipes()
    for title in RECIPES:
        assert title in found, f"docs/architecture.md has no recipe for {title!r} (has {sorted(found)})"
        assert any(t.endswith(".py") for t in _ticked(found[title])), f"recipe {title!r} names no file"


def test_every_file_a_recipe_names_exists():
    bad = []
    for title, text in recipes().items():
        for tok in _ticked(text):
            if "<" in tok or " " in tok or not (tok.endswith((".py", ".md", "/"))):
                continue
            if not (ROOT / tok).exists():
                bad.append(f"{title}: {tok}")
    assert not bad, "docs/architecture.md recipes name files that do not exist:\n" + "\n".join(bad)
