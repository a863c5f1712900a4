"""Robot geometry: the per-arm parameters of a 6-RSS rotary platform, loaded from TOML or a mapping."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import GeometryError, KinematicsError
from ._pose import Pose
from ._types import FloatArray, IntArray

__all__ = ["ARMS", "Geometry"]

ARMS = 6

# Keys of the [geometry] table and what each holds; the order is the order of to_mapping().
_POSITIVE_LENGTHS = ("base_radius", "crank_length", "rod_length", "platform_radius")
_LENGTHS = ("base_radius", "base_height", "crank_length", "rod_length", "platform_radius")
_ANGLES = ("drive_angles", "crank_directions", "platform_joint_angles")
_KEYS = (*_LENGTHS, *_ANGLES, "crank_branch", "drive_limits")


def _number(value: Any, key: str) -> float:
    # bool is an int subclass; `rod_length = true` is a typo, not 1 mm.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GeometryError(f"{key}: expected a number, got {value!r}", key)
    if not math.isfinite(value):
        raise GeometryError(f"{key}: must be finite, got {value!r}", key)
    return float(value)


def _per_arm(value: Any, key: str) -> FloatArray:
    if isinstance(value, list | tuple):
        if len(value) != ARMS:
            raise GeometryError(f"{key}: expected one number or a list of {ARMS}, got a list of {len(value)}", key)
        return np.array([_number(item, f"{key}[{index}]") for index, item in enumerate(value)])
    return np.full(ARMS, _number(value, key))


def _readonly(array: Any) -> Any:
    array.flags.writeable = False
    return array


@dataclass(frozen=True, slots=True, eq=False)
class Geometry:
    """The geometry of one robot, per arm, in SI units (metres, radians). Immutable; arrays are read-only.

    Build one with :meth:`default`, :meth:`from_toml` or :meth:`from_mapping` (mm/deg); the constructor
    takes SI arrays of shape (6,) and validates them the same way.

    Attributes
    ----------
    base_radius : ndarray, shape (6,)
        R_i, distance of drive i's axis position from the base centre, metres.
    base_height : ndarray, shape (6,)
        h_i, height of drive i's axis above the base plate (plane X0Y0), metres.
    crank_length, rod_length, platform_radius : ndarray, shape (6,)
        l1_i, l2_i and r_i, metres.
    drive_angles : ndarray, shape (6,)
        ξ_i, azimuth of drive i's position on the base, radians (a geometry constant, not a joint angle).
    crank_directions : ndarray, shape (6,)
        φ_i, azimuth of the vertical plane crank i swings in, radians.
    platform_joint_angles : ndarray, shape (6,)
        ζ_i, azimuth of platform joint i in the platform frame, radians.
    crank_branch : ndarray of int, shape (6,)
        −1 or +1 per arm: which of the two crank solutions the arm is assembled in.
    drive_limits : ndarray, shape (2,)
        Allowed range [min, max] of every drive angle θ_i1, radians.
    drive_positions : ndarray, shape (6, 3)
        D_i in U0, metres (derived).
    crank_u, crank_v : ndarray, shape (6, 3)
        Unit vectors u_i (crank at θ_i1 = 0) and v_i (normal of the crank plane) in U0 (derived).
    platform_joints : ndarray, shape (6, 3)
        p_i in the platform frame, metres (derived).
    home : Pose
        The pose with every crank level (all θ_i1 = 0) (derived): above the drives for crank_branch −1,
        below them (a hanging platform) for +1; for mixed branches, on the side of the majority.
    """

    base_radius: FloatArray
    base_height: FloatArray
    crank_length: FloatArray
    rod_length: FloatArray
    platform_radius: FloatArray
    drive_angles: FloatArray
    crank_directions: FloatArray
    platform_joint_angles: FloatArray
    crank_branch: IntArray
    drive_limits: FloatArray
    drive_positions: FloatArray = field(init=False, repr=False)
    crank_u: FloatArray = field(init=False, repr=False)
    crank_v: FloatArray = field(init=False, repr=False)
    platform_joints: FloatArray = field(init=False, repr=False)
    home: Pose = field(init=False, repr=False)
    # Affine map from a pose's [R row-major, P] (12,) to every arm's crank-plane coordinates
    # [a (6), b (6), c (6)] = _plane_map @ flat + _plane_offset: one matrix product per IK call.
    _plane_map: FloatArray = field(init=False, repr=False)
    _plane_offset: FloatArray = field(init=False, repr=False)
    # Packed per-arm parameters for the compiled solvers (kinematics/_compiled.py), read-only:
    # (l1, l2, l1² − l2², 2·l1, branch) for inverse kinematics and
    # (p_x, p_y, D_x, D_y, D_z, u_x, u_y, l1, l2, l2²/2) for forward kinematics, one row per arm.
    _arm_params: FloatArray = field(init=False, repr=False)
    _fk_params: FloatArray = field(init=False, repr=False)
    _shortest_rod: float = field(init=False, repr=False)
    # 1 / mean platform radius: the scale that turns ω into joint speed for the conditioning measure.
    _inv_mean_radius: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for key in (*_LENGTHS, *_ANGLES):
            array = np.array(getattr(self, key), dtype=np.float64)
            if array.shape != (ARMS,):
                raise GeometryError(f"{key}: expected shape ({ARMS},), got {array.shape}", key)
            if not np.all(np.isfinite(array)):
                raise GeometryError(f"{key}: must be finite, got {array.tolist()}", key)
            if key in _POSITIVE_LENGTHS and np.any(array <= 0.0):
                arm = int(np.argmax(array <= 0.0))
                raise GeometryError(f"{key}: must be positive, arm {arm} has {array[arm] * 1000.0:g} mm", key)
            object.__setattr__(self, key, _readonly(array))
        branch = np.array(self.crank_branch).reshape(-1)
        if branch.shape == (1,):
            branch = np.repeat(branch, ARMS)
        if branch.shape != (ARMS,) or not np.all(np.isin(branch, (-1, 1))):
            raise GeometryError(f"crank_branch: expected -1 or +1 (or a list of {ARMS}), got {branch.tolist()}",
                                "crank_branch")
        object.__setattr__(self, "crank_branch", _readonly(branch.astype(np.int64)))
        limits = np.array(self.drive_limits, dtype=np.float64)
        if limits.shape != (2,) or not np.all(np.isfinite(limits)):
            raise GeometryError(f"drive_limits: expected [min, max], got {limits.tolist()}", "drive_limits")
        if not -math.pi <= limits[0] < limits[1] <= math.pi:
            raise GeometryError(
                f"drive_limits: need -180° <= min < max <= 180°, got {np.degrees(limits).round(3).tolist()}°",
                "drive_limits",
            )
        object.__setattr__(self, "drive_limits", _readonly(limits))
        l1, l2 = self.crank_length, self.rod_length
        object.__setattr__(self, "_arm_params", _readonly(np.column_stack(
            (l1, l2, l1 * l1 - l2 * l2, 2.0 * l1, self.crank_branch.astype(np.float64)))))
        xi, phi, zeta = self.drive_angles, self.crank_directions, self.platform_joint_angles
        zeros = np.zeros(ARMS)
        object.__setattr__(self, "drive_positions", _readonly(
            np.column_stack((self.base_radius * np.cos(xi), self.base_radius * np.sin(xi), self.base_height))))
        object.__setattr__(self, "crank_u", _readonly(np.column_stack((np.cos(phi), np.sin(phi), zeros))))
        object.__setattr__(self, "crank_v", _readonly(np.column_stack((-np.sin(phi), np.cos(phi), zeros))))
        object.__setattr__(self, "platform_joints", _readonly(np.column_stack(
            (self.platform_radius * np.cos(zeta), self.platform_radius * np.sin(zeta), zeros))))
        object.__setattr__(self, "_fk_params", _readonly(np.column_stack(
            (self.platform_joints[:, :2], self.drive_positions, self.crank_u[:, :2], l1, l2, 0.5 * l2 * l2))))
        object.__setattr__(self, "_shortest_rod", float(self.rod_length.min()))
        object.__setattr__(self, "_inv_mean_radius", 1.0 / float(np.mean(self.platform_radius)))
        plane_map = np.zeros((3 * ARMS, 12))
        plane_offset = np.zeros(3 * ARMS)
        z_axis = np.array([0.0, 0.0, 1.0])
        for arm in range(ARMS):
            for row, axis in enumerate((self.crank_u[arm], self.crank_v[arm], z_axis)):
                # axis · (R p + P − D) = Σ_jk axis_j p_k R_jk + axis · P − axis · D
                plane_map[row * ARMS + arm, :9] = np.outer(axis, self.platform_joints[arm]).ravel()
                plane_map[row * ARMS + arm, 9:] = axis
                plane_offset[row * ARMS + arm] = -axis @ self.drive_positions[arm]
        object.__setattr__(self, "_plane_map", _readonly(plane_map))
        object.__setattr__(self, "_plane_offset", _readonly(plane_offset))
        object.__setattr__(self, "home", self._level_cranks_pose())

    def _level_cranks_pose(self) -> Pose:
        from ._forward import forward  # forward() needs a built Geometry; this is the only cycle

        # Seed straight above (or, for a robot assembled on the +1 branch, below) the base centre at the
        # mean height where each rod from a level crank's tip meets its platform joint with the platform
        # level. The side matters: with every crank level, the platform above the drives is the −1
        # branch's assembly and its mirror image below is the +1 branch's, so only one of the two is a
        # pose whose inverse kinematics give level cranks back.
        side = 1.0 if int(self.crank_branch.sum()) <= 0 else -1.0
        tips = self.drive_positions + self.crank_length[:, None] * self.crank_u
        horizontal = np.hypot(*(self.platform_joints[:, :2] - tips[:, :2]).T)
        if np.any(horizontal >= self.rod_length):
            arm = int(np.argmax(horizontal >= self.rod_length))
            raise GeometryError(f"rod_length: arm {arm}'s rod cannot reach its platform joint with the cranks "
                                "level; this geometry has no home pose", "rod_length")
        height = float(np.mean(self.base_height + side * np.sqrt(self.rod_length**2 - horizontal**2)))
        seed = Pose.from_xyzrpy(0.0, 0.0, height, 0.0, 0.0, 0.0)
        try:
            return forward(self, np.zeros(ARMS), seed, max_distance=0.5, max_angle=math.pi / 2).pose
        except KinematicsError as exc:
            raise GeometryError(f"no home pose: the platform cannot be assembled with every crank level ({exc})",
                                None) from exc

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> Geometry:
        """Geometry from the ``[geometry]`` table as a mapping, lengths in millimetres and angles in degrees.

        Every numeric key is one number (all arms) or a list of six; ``drive_limits`` is ``[min, max]``.

        Raises
        ------
        GeometryError
            On a missing or unknown key, a list of the wrong length, a non-numeric value or a
            non-positive length; the message and ``.key`` name the key.
        """
        if not isinstance(mapping, Mapping):
            raise GeometryError(f"geometry: expected a table, got {type(mapping).__name__}", "geometry")
        unknown = sorted(set(mapping) - set(_KEYS))
        if unknown:
            raise GeometryError(f"geometry.{unknown[0]}: unknown key (known: {', '.join(_KEYS)})",
                                f"geometry.{unknown[0]}")
        missing = [key for key in _KEYS if key not in mapping]
        if missing:
            raise GeometryError(f"geometry.{missing[0]}: missing key", f"geometry.{missing[0]}")
        values: dict[str, Any] = {}
        for key in _LENGTHS:
            values[key] = _per_arm(mapping[key], f"geometry.{key}") / 1000.0
        for key in _ANGLES:
            values[key] = np.radians(_per_arm(mapping[key], f"geometry.{key}"))
        branch = _per_arm(mapping["crank_branch"], "geometry.crank_branch")
        if not np.all(np.isin(branch, (-1.0, 1.0))):
            raise GeometryError(f"geometry.crank_branch: must be -1 or +1, got {mapping['crank_branch']!r}",
                                "geometry.crank_branch")
        values["crank_branch"] = branch.astype(np.int64)
        limits = mapping["drive_limits"]
        if not isinstance(limits, list | tuple) or len(limits) != 2:
            raise GeometryError(f"geometry.drive_limits: expected [min, max] in degrees, got {limits!r}",
                                "geometry.drive_limits")
        values["drive_limits"] = np.radians([_number(v, f"geometry.drive_limits[{i}]") for i, v in enumerate(limits)])
        try:
            return cls(**values)
        except GeometryError as exc:
            # The constructor names SI fields; a file's reader wants the dotted key it wrote.
            if exc.key is None:
                raise
            raise GeometryError(f"geometry.{exc}", f"geometry.{exc.key}") from exc

    @classmethod
    def from_toml(cls, path: str | Path) -> Geometry:
        """Geometry from the ``[geometry]`` table of a TOML file (mm/deg); other tables are ignored.

        Raises
        ------
        GeometryError
            If the file cannot be read or parsed, has no ``[geometry]`` table, or the table is
            invalid (see :meth:`from_mapping`).
        """
        path = Path(path)
        try:
            with path.open("rb") as stream:
                document = tomllib.load(stream)
        except OSError as exc:
            raise GeometryError(f"{path}: cannot read geometry file: {exc.strerror or exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise GeometryError(f"{path}: not valid TOML: {exc}") from exc
        if "geometry" not in document:
            raise GeometryError(f"{path}: no [geometry] table", "geometry")
        try:
            return cls.from_mapping(document["geometry"])
        except GeometryError as exc:
            raise GeometryError(f"{path}: {exc}", exc.key) from exc

    @classmethod
    def default(cls) -> Geometry:
        """The shipped bench-scale robot (``kinematics/data/default.toml``); home at z ≈ 153 mm."""
        resource = resources.files("kinematics.data").joinpath("default.toml")
        with resources.as_file(resource) as path:
            return cls.from_toml(path)

    def to_mapping(self) -> dict[str, Any]:
        """The ``[geometry]`` table, millimetres and degrees, JSON-serialisable; per-arm keys as lists of six.

        ``Geometry.from_mapping(g.to_mapping())`` rebuilds ``g`` (to the rounding of 1e-9 mm / 1e-9°).
        """
        mapping: dict[str, Any] = {}
        for key in _LENGTHS:
            mapping[key] = [round(v, 9) for v in (1000.0 * getattr(self, key)).tolist()]
        for key in _ANGLES:
            mapping[key] = [round(v, 9) for v in np.degrees(getattr(self, key)).tolist()]
        mapping["crank_branch"] = [int(v) for v in self.crank_branch]
        mapping["drive_limits"] = [round(v, 9) for v in np.degrees(self.drive_limits).tolist()]
        return mapping

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        return all(np.array_equal(getattr(self, key), getattr(other, key)) for key in _KEYS)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, key).tobytes() for key in _KEYS))
