"""Geometry files and mappings: the shipped default, per-arm values, and every kind of bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from kinematics import Geometry, GeometryError, KinematicsError, inverse

from .conftest import DEFAULT_MAPPING


def write_toml(path: Path, body: str) -> Path:
    path.write_text(body)
    return path


def toml_of(mapping: dict[str, Any]) -> str:
    lines = ["[geometry]"]
    for key, value in mapping.items():
        lines.append(f"{key} = {json.dumps(value)}")
    return "\n".join(lines) + "\n"


def test_default_is_the_issue_robot_in_si(geometry: Geometry) -> None:
    np.testing.assert_array_equal(geometry.base_radius, np.full(6, 0.100))
    np.testing.assert_array_equal(geometry.rod_length, np.full(6, 0.140))
    np.testing.assert_allclose(np.degrees(geometry.crank_directions), [-105, 105, 15, 225, 135, 345])
    np.testing.assert_allclose(np.degrees(geometry.drive_limits), [-80.0, 80.0])
    assert geometry.crank_branch.tolist() == [-1] * 6
    # D_0 from the issue's formula, by hand: (R cos ξ, R sin ξ, h).
    np.testing.assert_allclose(geometry.drive_positions[0],
                               [0.1 * math.cos(math.radians(-15)), 0.1 * math.sin(math.radians(-15)), 0.02])


def test_home_has_every_crank_level_at_about_153_mm(geometry: Geometry) -> None:
    home = geometry.home
    # With level cranks and a level platform, the rod spans the horizontal gap between crank tip and joint.
    tip = np.array([0.1 * math.cos(math.radians(-15)) + 0.03 * math.cos(math.radians(-105)),
                    0.1 * math.sin(math.radians(-15)) + 0.03 * math.sin(math.radians(-105))])
    joint = 0.065 * np.array([math.cos(math.radians(-45)), math.sin(math.radians(-45))])
    expected_z = 0.02 + math.sqrt(0.14**2 - float(np.sum((joint - tip) ** 2)))
    np.testing.assert_allclose(home.xyzrpy(), [0, 0, expected_z, 0, 0, 0], atol=1e-12)
    assert abs(expected_z - 0.153) < 0.001
    np.testing.assert_allclose(inverse(geometry, home).drive_angles, np.zeros(6), atol=1e-12)


def test_default_toml_and_mapping_agree(geometry: Geometry, tmp_path: Path) -> None:
    path = write_toml(tmp_path / "robot.toml", toml_of(DEFAULT_MAPPING))
    assert Geometry.from_toml(path) == geometry
    assert Geometry.from_mapping(DEFAULT_MAPPING) == geometry


def test_to_mapping_round_trips_through_json(geometry: Geometry) -> None:
    mapping = geometry.to_mapping()
    again = Geometry.from_mapping(json.loads(json.dumps(mapping)))
    for key in ("base_radius", "rod_length", "drive_angles", "platform_joint_angles", "drive_limits"):
        np.testing.assert_allclose(getattr(again, key), getattr(geometry, key), rtol=0, atol=1e-12)
    assert mapping["rod_length"] == [140.0] * 6
    assert mapping["drive_angles"] == [-15.0, 15.0, 105.0, 135.0, 225.0, 255.0]
    assert mapping["crank_branch"] == [-1] * 6


def test_other_tables_in_the_file_are_ignored(tmp_path: Path, geometry: Geometry) -> None:
    path = write_toml(tmp_path / "hexapod.toml", '[serial]\nport = "/dev/ttyACM0"\n\n' + toml_of(DEFAULT_MAPPING))
    assert Geometry.from_toml(path) == geometry


def test_per_arm_lists_are_kept_per_arm() -> None:
    mapping = dict(DEFAULT_MAPPING, rod_length=[140.0, 141.0, 139.5, 140.2, 140.0, 138.9], crank_branch=[-1] * 6)
    geometry = Geometry.from_mapping(mapping)
    np.testing.assert_allclose(geometry.rod_length, np.array(mapping["rod_length"]) / 1000.0)
    assert Geometry.from_mapping(geometry.to_mapping()).rod_length.tolist() == geometry.rod_length.tolist()


def test_geometry_is_immutable(geometry: Geometry) -> None:
    with pytest.raises(AttributeError):
        geometry.rod_length = np.zeros(6)  # type: ignore[misc]
    with pytest.raises(ValueError):
        geometry.rod_length[0] = 1.0
    with pytest.raises(ValueError):
        geometry.drive_positions[0, 0] = 1.0


BAD_MAPPINGS = [
    ({"rod_length": None}, "geometry.rod_length", "missing"),
    ({"base_height": None}, "geometry.base_height", "missing"),
    ({"rod_lenght": 140.0}, "geometry.rod_lenght", "unknown key"),
    ({"rod_length": [140.0] * 5}, "geometry.rod_length", "list of 5"),
    ({"drive_angles": [0.0] * 7}, "geometry.drive_angles", "list of 7"),
    ({"crank_length": 0.0}, "geometry.crank_length", "positive"),
    ({"platform_radius": [65.0, 65.0, -65.0, 65.0, 65.0, 65.0]}, "geometry.platform_radius", "arm 2"),
    ({"base_radius": "100"}, "geometry.base_radius", "number"),
    ({"rod_length": True}, "geometry.rod_length", "number"),
    ({"crank_directions": [0, 0, 0, float("nan"), 0, 0]}, "geometry.crank_directions[3]", "finite"),
    ({"crank_branch": 0}, "geometry.crank_branch", "-1 or +1"),
    ({"crank_branch": [1, -1, 1, -1, 1, 2]}, "geometry.crank_branch", "-1 or +1"),
    ({"drive_limits": 80.0}, "geometry.drive_limits", "[min, max]"),
    ({"drive_limits": [80.0, -80.0]}, "geometry.drive_limits", "min < max"),
    ({"drive_limits": [-200.0, 80.0]}, "geometry.drive_limits", "-180°"),
    ({"rod_length": 20.0}, "geometry.rod_length", "home"),
]


@pytest.mark.parametrize(("change", "key", "words"), BAD_MAPPINGS,
                         ids=[case[1] + ":" + case[2] for case in BAD_MAPPINGS])
def test_bad_mapping_names_the_key(change: dict[str, Any], key: str, words: str) -> None:
    mapping = {k: v for k, v in {**DEFAULT_MAPPING, **change}.items() if v is not None}
    with pytest.raises(GeometryError) as caught:
        Geometry.from_mapping(mapping)
    assert caught.value.key == key
    assert str(caught.value).startswith(key)
    assert words in str(caught.value)
    assert isinstance(caught.value, KinematicsError) and isinstance(caught.value, ValueError)


@pytest.mark.parametrize(("change", "key", "words"), BAD_MAPPINGS[:6], ids=[case[1] for case in BAD_MAPPINGS[:6]])
def test_bad_file_names_the_file_and_key(tmp_path: Path, change: dict[str, Any], key: str, words: str) -> None:
    mapping = {k: v for k, v in {**DEFAULT_MAPPING, **change}.items() if v is not None}
    path = write_toml(tmp_path / "robot.toml", toml_of(mapping))
    with pytest.raises(GeometryError) as caught:
        Geometry.from_toml(path)
    assert caught.value.key == key
    assert str(path) in str(caught.value) and key in str(caught.value) and words in str(caught.value)


def test_file_that_is_not_toml(tmp_path: Path) -> None:
    path = write_toml(tmp_path / "robot.toml", "[geometry\nrod_length = 140\n")
    with pytest.raises(GeometryError, match="not valid TOML") as caught:
        Geometry.from_toml(path)
    assert caught.value.__cause__ is not None


def test_file_without_geometry_table(tmp_path: Path) -> None:
    path = write_toml(tmp_path / "robot.toml", "[robot]\nrod_length = 140\n")
    with pytest.raises(GeometryError, match=r"no \[geometry\] table"):
        Geometry.from_toml(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(GeometryError, match="cannot read") as caught:
        Geometry.from_toml(tmp_path / "absent.toml")
    assert isinstance(caught.value.__cause__, OSError)


def test_geometry_table_that_is_not_a_table(tmp_path: Path) -> None:
    path = write_toml(tmp_path / "robot.toml", "geometry = 3\n")
    with pytest.raises(GeometryError, match="expected a table"):
        Geometry.from_toml(path)
