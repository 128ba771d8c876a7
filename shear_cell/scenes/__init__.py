"""Scenes: YAML files naming the effects a simulation asks for.

:mod:`~shear_cell.scenes.spec` holds the frozen dataclasses (SI units),
:mod:`~shear_cell.scenes.schema` the validation, :mod:`~shear_cell.scenes.loader`
the files, overrides and YAML round trip, :mod:`~shear_cell.scenes.physics_checks`
the warnings about unphysical regimes. This package only re-exports.

Examples
--------
>>> from shear_cell.scenes import load_scene, scene_to_yaml, scene_from_yaml
>>> scene = load_scene("paper", ["drive.omega=0.01"])
>>> scene.drive.omega
0.01
>>> scene_from_yaml(scene_to_yaml(scene, seed=3)) == (scene, 3)
True
"""
from __future__ import annotations

from shear_cell.scenes.loader import (
    SEED_KEY,
    list_scenes,
    load_scene,
    parse_override,
    read_scene_file,
    scene_dir,
    scene_from_mapping,
    scene_from_yaml,
    scene_to_yaml,
)
from shear_cell.scenes.physics_checks import SceneWarning, scene_warnings
from shear_cell.scenes.schema import validate_scene
from shear_cell.scenes.spec import Scene

__all__ = [
    "SEED_KEY",
    "Scene",
    "SceneWarning",
    "list_scenes",
    "load_scene",
    "parse_override",
    "read_scene_file",
    "scene_dir",
    "scene_from_mapping",
    "scene_from_yaml",
    "scene_to_yaml",
    "scene_warnings",
    "validate_scene",
]
