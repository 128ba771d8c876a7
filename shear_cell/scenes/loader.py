"""Loading scenes: shipped files by name or YAML files by path, overrides, YAML round trip.

A scene file carries only what it switches on; every other parameter takes
its default from :mod:`shear_cell.scenes.spec`. Shipped scenes live next to
this module (``<name>.yaml``) and are installed under
``share/shear_cell/scenes``. Validation is :mod:`shear_cell.scenes.schema`.

The YAML reader is a safe loader with two stricter rules: ``1e-4`` is a
float (the YAML 1.2 rule), and a key given twice in one mapping is an error
naming the key and both lines (plain YAML keeps the last silently).
"""
from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from shear_cell.errors import ParameterError, SceneError
from shear_cell.scenes.schema import (
    SECTIONS,
    TOP_LEVEL_KEYS,
    build_section,
    check_key,
    field_names,
    suggest,
    validate_scene,
)
from shear_cell.scenes.spec import Scene
from shear_cell.seeds import check_seed

__all__ = [
    "SEED_KEY",
    "DuplicateKeyError",
    "list_scenes",
    "load_scene",
    "parse_override",
    "read_scene_file",
    "scene_dir",
    "scene_from_mapping",
    "scene_from_yaml",
    "scene_to_yaml",
]

SEED_KEY = "seed"


class DuplicateKeyError(yaml.YAMLError):
    """A mapping key given twice (lines are 1-based)."""

    def __init__(self, key: Any, line: int, first_line: int) -> None:
        self.key = key
        self.line = line
        self.first_line = first_line
        super().__init__(f"duplicate key {key!r} on line {line} (first given on line {first_line}); "
                         "give each key once")


class _Loader(yaml.SafeLoader):
    """Safe YAML loader: ``1e-4`` is a float (YAML 1.2 rule); duplicate keys are an error."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _value in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                if key in seen:
                    raise DuplicateKeyError(key, line, seen[key])
                seen[key] = line
            except TypeError:  # an unhashable key: the base class reports it
                break
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


def _load_yaml(text: str, where: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # _Loader is a SafeLoader
    except DuplicateKeyError as err:
        raise SceneError(f"{where}: {err}") from err
    except yaml.YAMLError as err:
        raise SceneError(f"{where}: invalid YAML: {err}") from err


def read_scene_file(path: Path) -> str:
    """The text of a scene file (UTF-8).

    Raises
    ------
    SceneError
        If the file cannot be read or is not UTF-8 text (naming the path).
    """
    try:
        return path.read_text(encoding="utf8")
    except UnicodeDecodeError as err:
        raise SceneError(f"{path}: not a UTF-8 text file (byte {err.start}: {err.reason}); "
                         "save the scene as UTF-8") from err
    except OSError as err:
        raise SceneError(f"{path}: cannot read the scene file ({err.strerror or err})") from err


def scene_dir() -> Path:
    """Directory of the shipped scene files (package data)."""
    return Path(__file__).resolve().parent


def _shipped() -> dict[str, Path]:
    return {p.stem: p for p in sorted(scene_dir().glob("*.yaml"))}


def list_scenes() -> dict[str, str]:
    """Shipped scenes: name -> one-line description."""
    out: dict[str, str] = {}
    for name, path in _shipped().items():
        data = _load_yaml(read_scene_file(path), str(path))
        desc = data.get("description", "") if isinstance(data, Mapping) else ""
        out[name] = " ".join(str(desc).split())
    return out


def scene_from_mapping(data: Mapping[str, Any], *, default_name: str = "custom") -> tuple[Scene, int | None]:
    """Build and validate a Scene from a parsed YAML mapping.

    Parameters
    ----------
    data : Mapping
        Top-level keys ``name``, ``description``, optional ``seed`` and the
        sections of :class:`~shear_cell.scenes.spec.Scene`.
    default_name : str
        Name used when ``data`` has none.

    Returns
    -------
    (Scene, int or None)
        The validated scene and the recorded seed (None if absent).

    Raises
    ------
    ParameterError
        Unknown section/key (with a suggestion), wrong type, out of range.
    """
    if not isinstance(data, Mapping):
        raise ParameterError("scene", data, "a YAML mapping of sections")
    sections: dict[str, Any] = {}
    top: dict[str, Any] = {"name": default_name}
    seed: int | None = None
    for raw_key, value in data.items():
        key = str(raw_key)
        if key in TOP_LEVEL_KEYS:
            top[key] = value if isinstance(value, str) else ("" if value is None else str(value))
        elif key == SEED_KEY:
            seed = None if value is None else check_seed(value, SEED_KEY)
        elif key in SECTIONS:
            sections[key] = build_section(key, value if value is not None else {})
        else:
            allowed = list(SECTIONS) + list(TOP_LEVEL_KEYS) + [SEED_KEY]
            raise ParameterError(key, value,
                                 "one of " + ", ".join(allowed) + suggest(key, allowed))
    scene = Scene(**top, **sections)
    return validate_scene(scene), seed


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``"section.key=value"`` (value parsed as a YAML scalar or list).

    Raises
    ------
    ParameterError
        Malformed text or unknown ``section.key``.
    """
    if "=" not in text:
        raise ParameterError("--set", text, "section.key=value, e.g. spring.kappa=0.5")
    dotted, _, raw = text.partition("=")
    dotted = dotted.strip()
    if dotted.count(".") != 1:
        raise ParameterError("--set", text, "section.key=value with exactly one dot in the key")
    section, key = dotted.split(".")
    check_key(section, key, raw.strip())
    value = _load_yaml(raw, f"--set {dotted}") if raw.strip() else None
    if value is None:
        raise ParameterError(dotted, raw, "a value after '=' (YAML scalar or [list])")
    return section, key, value


def _apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    for text in overrides:
        section, key, value = parse_override(text)
        part = out.get(section)
        if not isinstance(part, dict):
            part = {}
        part[key] = value
        out[section] = part
    return out


def _resolve_path(name_or_path: str) -> tuple[Path, str]:
    path = Path(name_or_path)
    if path.suffix in {".yaml", ".yml"} or path.is_file() or "/" in name_or_path:
        if not path.is_file():
            raise SceneError(f"scene file {str(path)!r} does not exist")
        return path, path.stem
    shipped = _shipped()
    if name_or_path not in shipped:
        raise SceneError(
            f"unknown scene {name_or_path!r}: expected a shipped scene "
            f"({', '.join(shipped)}) or a path to a .yaml file{suggest(name_or_path, shipped)}",
        )
    return shipped[name_or_path], name_or_path


def load_scene(name_or_path: str, overrides: Sequence[str] = ()) -> Scene:
    """Load a shipped scene by name, or a scene file by path, and validate it.

    Parameters
    ----------
    name_or_path : str
        A shipped scene name (see :func:`list_scenes`) or a path to a YAML file.
    overrides : sequence of str
        ``"section.key=value"`` strings applied on top of the file, in
        order; values are parsed as YAML scalars or lists (``[1, 2]``).

    Returns
    -------
    Scene
        The fully resolved, validated scene. A ``seed`` key in the file is
        ignored here (use :func:`scene_from_yaml` to read it).

    Raises
    ------
    SceneError
        File missing, unknown scene name or invalid YAML.
    ParameterError
        Unknown key, wrong type or out-of-range value (file or override).
    """
    path, stem = _resolve_path(name_or_path)
    data = _load_yaml(read_scene_file(path), str(path))
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise SceneError(f"{path}: a scene file must be a YAML mapping of sections")
    data = _apply_overrides(dict(data), overrides)
    scene, _seed = scene_from_mapping(data, default_name=stem)
    return scene


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # shortest repr: round-trips exactly
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    if value is None:
        return "null"
    return json.dumps(str(value), ensure_ascii=False)  # a valid YAML double-quoted scalar


def scene_to_yaml(scene: Scene, seed: int | None = None) -> str:
    """Serialize a fully resolved scene (every parameter) and its seed as YAML.

    Floats are written with :func:`repr`, so :func:`scene_from_yaml` gives
    back an equal Scene, bit for bit.
    """
    lines = [
        "# shear_cell scene, fully resolved (SI units)",
        f"name: {_scalar(scene.name)}",
        f"description: {_scalar(scene.description)}",
        f"{SEED_KEY}: {_scalar(seed)}",
    ]
    for section in SECTIONS:
        part = getattr(scene, section)
        lines.append(f"{section}:")
        lines.extend(f"  {key}: {_scalar(getattr(part, key))}" for key in field_names(section))
    return "\n".join(lines) + "\n"


def scene_from_yaml(text: str) -> tuple[Scene, int | None]:
    """Parse the output of :func:`scene_to_yaml` (or any scene YAML) -> (scene, seed)."""
    data = _load_yaml(text, "scene YAML")
    return scene_from_mapping(data if data is not None else {})
