"""Platform poses: position of the platform frame's origin and its orientation, in the base frame U0."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import PoseError
from ._kernels import kernel_input, kernels
from ._types import FloatArray

__all__ = ["Pose", "rotation_from_rpy", "rotations_from_rpy"]


def _pose_buffer_python(x: float, y: float, z: float, roll: float, pitch: float, yaw: float, out: FloatArray) -> None:
    """``_compiled.pose_buffer`` in plain Python, for a process that has not loaded the kernels (the REST API's
    builds the poses of its requests with it, without numba); the same operations, so the same bits."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[:15] = (
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
        x, y, z, roll, pitch, yaw,
    )


if TYPE_CHECKING:  # the kernels' signatures; at run time, stand-ins until the first call loads them (_kernels)
    from ._compiled import pose_buffer, rotations_solve
else:
    pose_buffer, rotations_solve = kernels(__name__, "pose_buffer", "rotations_solve",
                                           twins={"pose_buffer": _pose_buffer_python})


def _rotation_class() -> Any:
    """scipy's ``Rotation``, imported at the first conversion that needs it: scipy.spatial costs a process ~40 MB,
    and only conversions from and to matrices and quaternions use it, never a solve."""
    from scipy.spatial.transform import Rotation

    return Rotation


def _buffer(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> FloatArray:
    """A read-only [R row-major (9), P (3), roll, pitch, yaw] buffer, the layout a ``Pose`` is views of."""
    buffer = np.empty(15)
    pose_buffer(x, y, z, roll, pitch, yaw, buffer)
    buffer.flags.writeable = False
    return buffer


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation matrix R = Rz(yaw) · Ry(pitch) · Rx(roll) (roll, pitch, yaw about the fixed base axes).

    Written out rather than through ``scipy.spatial.transform.Rotation.from_euler("xyz", ...)``, which
    gives the same matrix (the tests check it) but costs ~20 µs. In plain Python, not through the compiled
    ``pose_buffer`` that poses use: for one matrix on its own, numba's dispatch costs more (2.4 against
    1.6 µs).

    Parameters
    ----------
    roll, pitch, yaw : float
        Angles in radians about the base frame's x, y and z axes, applied in that order.

    Returns
    -------
    ndarray, shape (3, 3)
        Maps platform-frame coordinates to base-frame coordinates.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    ]).reshape(3, 3)


def rotations_from_rpy(rpy: Any) -> FloatArray:
    """Rotation matrices R = Rz(yaw) · Ry(pitch) · Rx(roll) for a stack of angles.

    Parameters
    ----------
    rpy : array_like, shape (N, 3)
        Roll, pitch, yaw in radians.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        Each maps platform-frame coordinates to base-frame coordinates.
    """
    angles = kernel_input(np.asarray(rpy, dtype=np.float64).reshape(-1, 3))
    rotations = np.empty((len(angles), 9))
    rotations_solve(angles, rotations)
    return rotations.reshape(-1, 3, 3)


def _vector(value: Any, shape: tuple[int, ...], name: str) -> FloatArray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PoseError(f"{name} must be numeric, got {value!r}") from exc
    if array.shape != shape:
        raise PoseError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise PoseError(f"{name} must be finite, got {array.tolist()}")
    return array


@dataclass(frozen=True, slots=True, eq=False)
class Pose:
    """Pose of the platform frame in the base frame U0.

    The platform frame has its origin at the centre of the platform joints' circle and its z axis
    along the platform normal; orientation is roll, pitch, yaw about the fixed base axes,
    R = Rz(yaw) · Ry(pitch) · Rx(roll). The arrays are read-only.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Origin of the platform frame in U0, metres.
    rpy : ndarray, shape (3,)
        Roll, pitch, yaw in radians.
    rotation : ndarray, shape (3, 3)
        R, mapping platform-frame vectors to U0 (derived from ``rpy``).
    """

    position: FloatArray
    rpy: FloatArray
    rotation: FloatArray = field(init=False)
    # [R row-major (9), position (3)] in one buffer; position and rotation are views of it, and the
    # inverse kinematics maps it to every arm's crank-plane coordinates with one matrix product.
    _flat: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        position = _vector(self.position, (3,), "position")
        rpy = _vector(self.rpy, (3,), "rpy")
        self._fill(_buffer(*position.tolist(), *rpy.tolist()))

    def _fill(self, buffer: FloatArray) -> None:
        """Take views of a read-only ``[R row-major (9), P (3), roll, pitch, yaw, ...]`` buffer, unchecked.

        Every pose is built this way, from :func:`_buffer` or straight from the buffer the forward
        kinematics wrote, which saves redoing its trigonometry.
        """
        flat = buffer[:12]
        object.__setattr__(self, "_flat", flat)
        object.__setattr__(self, "rotation", flat[:9].reshape(3, 3))
        object.__setattr__(self, "position", flat[9:])
        object.__setattr__(self, "rpy", buffer[12:15])

    @classmethod
    def _from_buffer(cls, buffer: FloatArray) -> Pose:
        """A pose on ``buffer`` (see :meth:`_fill`), without validation."""
        pose = object.__new__(cls)
        pose._fill(buffer)
        return pose

    def __reduce__(self) -> tuple[Any, ...]:
        # One buffer, rebuilt into read-only views as every pose is. The dataclass default pickles the four views
        # as four separate, writable arrays, and took most of the ~50 µs of pickling a state snapshot (the daemon
        # does that for each new snapshot the REST API reads: its API runs in another process).
        return _pose_from_bytes, (self._flat.tobytes() + self.rpy.tobytes(),)

    @classmethod
    def from_xyzrpy(cls, x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> Pose:
        """Pose from a position in metres and roll, pitch, yaw in radians (R = Rz(yaw)·Ry(pitch)·Rx(roll)).

        Raises
        ------
        PoseError
            If a value is not a finite number.
        """
        # The control loop builds one pose per tick: plain floats skip the array validation path.
        try:
            values = [float(x), float(y), float(z), float(roll), float(pitch), float(yaw)]
        except (TypeError, ValueError) as exc:
            raise PoseError(f"pose coordinates must be numbers, got {(x, y, z, roll, pitch, yaw)!r}") from exc
        if not all(map(math.isfinite, values)):
            raise PoseError(f"pose coordinates must be finite, got {values}")
        return cls._from_buffer(_buffer(*values))

    @classmethod
    def from_rotation_matrix(cls, position: Any, rotation: Any) -> Pose:
        """Pose from a position (3,) in metres and a rotation matrix (3, 3) mapping platform to base.

        Raises
        ------
        PoseError
            If ``rotation`` is not orthonormal with determinant +1 (to 1e-9).
        """
        matrix = _vector(rotation, (3, 3), "rotation")
        if not np.allclose(matrix @ matrix.T, np.eye(3), atol=1e-9) or np.linalg.det(matrix) <= 0.0:
            raise PoseError(f"rotation is not a proper rotation matrix: {matrix.tolist()}")
        rpy = _rotation_class().from_matrix(matrix).as_euler("xyz")
        return cls(_vector(position, (3,), "position"), rpy)

    @classmethod
    def from_matrix(cls, transform: Any) -> Pose:
        """Pose from a homogeneous transform (4, 4), base_from_platform, translation in metres."""
        matrix = _vector(transform, (4, 4), "transform")
        if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
            raise PoseError(f"transform's last row must be [0, 0, 0, 1], got {matrix[3].tolist()}")
        return cls.from_rotation_matrix(matrix[:3, 3], matrix[:3, :3])

    @classmethod
    def from_quaternion(cls, position: Any, quaternion: Any) -> Pose:
        """Pose from a position (3,) in metres and a unit quaternion (4,) in scalar-last order (x, y, z, w).

        Raises
        ------
        PoseError
            If the quaternion's norm is not 1 (to 1e-6): a silently normalised typo is worse than an error.
        """
        quat = _vector(quaternion, (4,), "quaternion")
        if abs(float(np.linalg.norm(quat)) - 1.0) > 1e-6:
            raise PoseError(f"quaternion must have unit norm, got {quat.tolist()}")
        rpy = _rotation_class().from_quat(quat).as_euler("xyz")
        return cls(_vector(position, (3,), "position"), rpy)

    def moved(self, translation: tuple[float, float, float], rotvec: tuple[float, float, float]) -> Pose:
        """This pose translated by ``translation`` (m, base frame) and turned by the rotation vector ``rotvec``
        (rad, base frame): position + translation, orientation Exp(rotvec) · R.

        What a trajectory sample is (the control loop makes one per tick), written out in floats: Rodrigues, one
        3×3 product and the roll/pitch/yaw read-back cost less by hand than numpy's or scipy's per-call overhead.
        The arguments are not checked; a non-finite one gives a non-finite pose.
        """
        cx, cy, cz = rotvec
        r = self._flat.tolist()
        theta2 = cx * cx + cy * cy + cz * cz
        if theta2 >= 1e-24:
            theta = math.sqrt(theta2)
            a = math.sin(theta) / theta
            b = (1.0 - math.cos(theta)) / theta2
            e00, e01, e02 = 1.0 - b * (cy * cy + cz * cz), b * cx * cy - a * cz, b * cx * cz + a * cy
            e10, e11, e12 = b * cx * cy + a * cz, 1.0 - b * (cx * cx + cz * cz), b * cy * cz - a * cx
            e20, e21, e22 = b * cx * cz - a * cy, b * cy * cz + a * cx, 1.0 - b * (cx * cx + cy * cy)
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = r[:9]
            r[:9] = (
                e00 * r00 + e01 * r10 + e02 * r20, e00 * r01 + e01 * r11 + e02 * r21, e00 * r02 + e01 * r12 + e02 * r22,
                e10 * r00 + e11 * r10 + e12 * r20, e10 * r01 + e11 * r11 + e12 * r21, e10 * r02 + e11 * r12 + e12 * r22,
                e20 * r00 + e21 * r10 + e22 * r20, e20 * r01 + e21 * r11 + e22 * r21, e20 * r02 + e21 * r12 + e22 * r22,
            )
        r[9] += translation[0]
        r[10] += translation[1]
        r[11] += translation[2]
        # R = Rz(yaw)·Ry(pitch)·Rx(roll): R20 = -sin(pitch), R21/R22 = tan(roll), R10/R00 = tan(yaw).
        r.append(math.atan2(r[7], r[8]))
        r.append(-math.asin(max(-1.0, min(1.0, r[6]))))
        r.append(math.atan2(r[3], r[0]))
        buffer = np.array(r)
        buffer.flags.writeable = False
        return Pose._from_buffer(buffer)

    def xyzrpy(self) -> FloatArray:
        """The pose as ``[x, y, z, roll, pitch, yaw]``, shape (6,), metres and radians (a new array)."""
        return np.concatenate((self.position, self.rpy))

    def quaternion(self) -> FloatArray:
        """Orientation as a unit quaternion, shape (4,), scalar-last (x, y, z, w), sign chosen with w ≥ 0."""
        quat: FloatArray = _rotation_class().from_matrix(self.rotation).as_quat(canonical=True)
        return quat

    def matrix(self) -> FloatArray:
        """Homogeneous transform base_from_platform, shape (4, 4), translation in metres."""
        transform = np.eye(4)
        transform[:3, :3] = self.rotation
        transform[:3, 3] = self.position
        return transform

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pose):
            return NotImplemented
        return bool(np.array_equal(self.position, other.position) and np.array_equal(self.rpy, other.rpy))

    def __hash__(self) -> int:
        return hash((self.position.tobytes(), self.rpy.tobytes()))

    def __repr__(self) -> str:
        x, y, z = (1000.0 * self.position).tolist()
        roll, pitch, yaw = np.degrees(self.rpy).tolist()
        return (
            f"Pose(x={x:.3f} mm, y={y:.3f} mm, z={z:.3f} mm, "
            f"roll={roll:.3f}°, pitch={pitch:.3f}°, yaw={yaw:.3f}°)"
        )


def _pose_from_bytes(data: bytes) -> Pose:
    """Unpickle a :class:`Pose` (see ``Pose.__reduce__``): 15 float64, read-only like every pose's buffer."""
    return Pose._from_buffer(np.frombuffer(data, dtype=np.float64))
