"""Load scene and rig YAML files into validated specs.

Errors are :class:`SceneError` with one line: the file, the key path and what
was expected, e.g. ``tank.yaml: targets.0.size_m.1: Input should be greater
than 0 (got -1.0)``.

Every YAML file this module reads (scenes, rigs, boards, missions) goes
through :class:`StrictYamlLoader`: a key repeated in one mapping is an error
naming the key and both lines (PyYAML keeps the last one silently), and
aliases may expand to at most :data:`MAX_ALIAS_NODES` nodes in all (a YAML
"billion laughs" file of a few hundred bytes otherwise expands to 10^9
nodes); a recursive alias is refused too. Long values in error lines are cut
(:func:`short_value`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from bsl_base.errors import BslError
from scenes.schema import RigSpec, SceneSpec

PACKAGE_DIR = Path(__file__).resolve().parent
RIGS_DIR = PACKAGE_DIR / "rigs"

MAX_ALIAS_NODES = 5000
"""Most YAML nodes that aliases (``*name``, merges ``<<: *name``) may add to a file in all, counted as
the fully expanded size of each aliased node (the bundled rig's ``right: *camera`` adds 57)."""

MAX_VALUE_CHARS = 200
"""Longest value (repr) an error line quotes; longer ones are cut with ``...``."""


class SceneError(BslError):
    """A scene or rig file is missing, malformed or invalid."""


class YamlRefused(yaml.YAMLError):
    """A YAML file that parses but is refused (duplicate key, alias bomb); ``where`` is the key path."""

    def __init__(self, where: str, message: str):
        super().__init__(f"{where or '<top>'}: {message}")
        self.where, self.message = where, message


def short_value(v: Any, limit: int = MAX_VALUE_CHARS) -> str:
    """``v`` as an error line quotes it: a number as written when short (``-0.005``), else with 6
    significant digits (``1e+308``, never 309 digits); anything else its repr cut to ``limit`` characters."""
    if isinstance(v, bool):
        return repr(v)
    if isinstance(v, int) and abs(v) < 10**12:
        return repr(v)
    if isinstance(v, float) and len(repr(v)) <= 12:
        return repr(v)
    if isinstance(v, (int, float)):
        try:
            return f"{float(v):.6g}"
        except OverflowError:  # an int past float's range
            return f"an integer of ~{int(v.bit_length() * 0.30103) + 1} digits"
    return cut(repr(v), limit)


def cut(text: str, limit: int = MAX_VALUE_CHARS) -> str:
    """``text`` cut to ``limit`` characters (``...`` marks the cut)."""
    return text if len(text) <= limit else text[:limit] + "..."


class StrictYamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses duplicate mapping keys and aliases past :data:`MAX_ALIAS_NODES`.

    Both checks run while the file is composed (before any Python object is built), so an alias bomb
    costs only its own size. Raises :class:`YamlRefused` naming the key path and the line(s)."""

    def __init__(self, stream):
        super().__init__(stream)
        self._path: list[str] = []
        self._open_anchors: set[str] = set()
        self._alias_nodes = 0
        self._sizes: dict[int, int] = {}

    def _where(self) -> str:
        return ".".join(p for p in self._path if p is not None)

    def _expanded_size(self, node) -> int:
        """Nodes of ``node`` with every alias inside it expanded (memoised per node: linear time)."""
        got = self._sizes.get(id(node))
        if got is not None:
            return got
        if isinstance(node, yaml.SequenceNode):
            n = 1 + sum(self._expanded_size(c) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            n = 1 + sum(self._expanded_size(k) + self._expanded_size(v) for k, v in node.value)
        else:
            n = 1
        self._sizes[id(node)] = n
        return n

    def compose_node(self, parent, index):
        if isinstance(index, yaml.ScalarNode):
            seg = cut(index.value, 40)
        elif isinstance(index, int):
            seg = str(index)
        else:  # the root, or a mapping key itself
            seg = None
        self._path.append(seg)
        try:
            if self.check_event(yaml.AliasEvent):
                event = self.peek_event()
                line = event.start_mark.line + 1
                if event.anchor in self._open_anchors:
                    raise YamlRefused(self._where(), f"alias *{cut(event.anchor, 40)} at line {line} refers to a "
                                      f"node that contains it (a recursive alias); expected a finite tree")
                if event.anchor in self.anchors:
                    self._alias_nodes += self._expanded_size(self.anchors[event.anchor])
                    if self._alias_nodes > MAX_ALIAS_NODES:
                        raise YamlRefused(self._where(), f"aliases expand to more than {MAX_ALIAS_NODES} nodes "
                                          f"(*{cut(event.anchor, 40)} at line {line}: a YAML alias bomb?); "
                                          f"expected at most {MAX_ALIAS_NODES} nodes added by aliases in all")
                return super().compose_node(parent, index)
            event = self.peek_event()
            anchor = getattr(event, "anchor", None)
            opened = anchor is not None and isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent))
            if opened:
                self._open_anchors.add(anchor)
            try:
                return super().compose_node(parent, index)
            finally:
                if opened:
                    self._open_anchors.discard(anchor)
        finally:
            self._path.pop()

    def compose_mapping_node(self, anchor):
        node = super().compose_mapping_node(anchor)
        seen: dict[tuple, int] = {}
        for key, _ in node.value:
            if not isinstance(key, yaml.ScalarNode) or key.tag == "tag:yaml.org,2002:merge":
                continue
            line = key.start_mark.line + 1
            k = (key.tag, key.value)
            if k in seen:
                where = ".".join(p for p in [*self._path, cut(key.value, 40)] if p is not None)
                raise YamlRefused(where, f"duplicate key at lines {seen[k]} and {line} (YAML would silently keep "
                                  f"only the last); expected each key once in a mapping")
            seen[k] = line
        return node


def _read_yaml(path: Path) -> Any:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneError(f"{path}: file not found") from None
    except OSError as e:
        raise SceneError(f"{path}: cannot read ({e.strerror})") from None
    try:
        data = yaml.load(text, Loader=StrictYamlLoader)  # noqa: S506 (a SafeLoader)
    except YamlRefused as e:
        raise SceneError(f"{path}: {e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise SceneError(f"{path}:{where}: malformed YAML ({cut(problem)})") from None
    if not isinstance(data, dict):
        raise SceneError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def _key_path(loc: tuple, data: Any) -> str:
    """``loc`` as the key path a user sees in the file: validator names and the
    tags pydantic adds for a tagged union (``targets.0.plane.size_m``: the
    target's ``type``) are dropped."""
    out, cur, tag_skipped = [], data, False
    for p in loc:
        if str(p).startswith("function-"):
            continue
        if not tag_skipped and isinstance(cur, dict) and isinstance(p, str) and cur.get("type") == p:
            tag_skipped = True
            continue
        out.append(str(p))
        tag_skipped = False
        if isinstance(cur, dict):
            cur = cur.get(p)
        elif isinstance(cur, (list, tuple)) and isinstance(p, int) and 0 <= p < len(cur):
            cur = cur[p]
        else:
            cur = None
    return ".".join(out)


def _one_line(path: Path, err: ValidationError, data: Any = None, prefix: str = "") -> str:
    first = err.errors()[0]
    loc = prefix + _key_path(first["loc"], data)
    msg = first["msg"].removeprefix("Value error, ")
    msg = cut(msg)
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    elif "input" in first and first["type"] not in ("missing",) and not isinstance(first["input"], dict):
        msg += f" (got {short_value(first['input'])})"
    more = len(err.errors()) - 1
    tail = f" [and {more} more error{'s' if more > 1 else ''}]" if more else ""
    return f"{path}: {loc or '<top>'}: {msg}{tail}"


def _resolve_rig(value: Any, base: Path, path: Path) -> tuple[dict, Path | None]:
    if isinstance(value, str):
        p = Path(value)
        candidates = [p] if p.is_absolute() else [base / p, RIGS_DIR / p, RIGS_DIR / f"{value}.yaml"]
        for c in candidates:
            if c.is_file():
                return _read_yaml(c), c
        where = str(p) if p.is_absolute() else f"{base} and {RIGS_DIR}"
        raise SceneError(f"{path}: rig: rig file {value!r} not found (looked in {where})")
    return value, None


def load_rig(path: str | Path) -> RigSpec:
    """Load and validate a rig YAML file."""
    path = Path(path)
    data = _read_yaml(path)
    try:
        return RigSpec.model_validate(data)
    except ValidationError as e:
        raise SceneError(_one_line(path, e, data)) from None


def load_board(path: str | Path):
    """Load a calibration board YAML: the scene schema's board target fields (``pattern``,
    ``squares: [cols, rows]``, ``square_m``, ``marker_m`` for ChArUco, ``dictionary``), e.g.
    ``{pattern: checkerboard, squares: [9, 7], square_m: 0.03}``; ``type: board`` may be given.
    Returns a :class:`scenes.boards.Board`; errors name the file and the key."""
    from scenes.schema import BoardTarget

    path = Path(path)
    data = _read_yaml(path)
    if data.get("type", "board") != "board":
        raise SceneError(f"{path}: type: expected 'board' (a board file holds one board's geometry), "
                         f"got {data['type']!r}")
    try:
        return BoardTarget.model_validate({**data, "type": "board"}).board()
    except ValidationError as e:
        raise SceneError(_one_line(path, e, data)) from None


def load_mission(path: str | Path):
    """Load a mission file (``*.mission.yaml``, :class:`scenes.mission.MissionSpec`).

    Returns ``(spec, scene_path)``: the scene path resolved against the mission
    file's folder. Errors are one-line :class:`SceneError` (file, key path, what
    was expected), like a scene's.
    """
    from scenes.mission import MissionSpec

    path = Path(path)
    data = _read_yaml(path)
    try:
        spec = MissionSpec.model_validate(data)
    except ValidationError as e:
        raise SceneError(_one_line(path, e, data)) from None
    scene = (path.parent / spec.scene).resolve()
    if not scene.is_file():
        raise SceneError(f"{path}: scene: {spec.scene!r} not found next to the mission file")
    return spec, scene


def scene_from_dict(data: dict, path: str | Path = "<scene>", base_dir: str | Path | None = None) -> SceneSpec:
    """Validate a scene mapping. ``rig`` may be a file name; mesh ``file``
    entries and ``motion.poses_file.file`` are resolved against ``base_dir``
    (default: the scene's folder)."""
    path = Path(path)
    base = Path(base_dir) if base_dir is not None else path.parent
    data = dict(data)
    if "rig" in data:
        rig, rig_path = _resolve_rig(data["rig"], base, path)
        if rig_path is not None:
            try:
                RigSpec.model_validate(rig)
            except ValidationError as e:
                raise SceneError(_one_line(rig_path, e, rig)) from None
        data["rig"] = rig
    targets = data.get("targets")
    if isinstance(targets, list):
        data["targets"] = [
            {**t, "file": str((base / t["file"]).resolve())}
            if isinstance(t, dict) and t.get("type") == "mesh" and isinstance(t.get("file"), str) else t
            for t in targets
        ]
    motion = data.get("motion")
    if isinstance(motion, dict) and isinstance(motion.get("poses_file"), dict) \
            and isinstance(motion["poses_file"].get("file"), str):
        pf = motion["poses_file"]
        data["motion"] = {**motion, "poses_file": {**pf, "file": str((base / pf["file"]).resolve())}}
    try:
        return SceneSpec.model_validate(data)
    except ValidationError as e:
        raise SceneError(_one_line(path, e, data)) from None


def load_scene(path: str | Path) -> SceneSpec:
    """Load and validate a scene YAML file (the rig inline or by file name)."""
    path = Path(path)
    return scene_from_dict(_read_yaml(path), path)


def dump_scene(scene: SceneSpec) -> str:
    """The fully resolved scene (rig inlined) as YAML text."""
    return yaml.safe_dump(scene.model_dump(mode="json"), sort_keys=False)
