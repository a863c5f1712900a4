"""Kinematics of the 6-RSS rotary parallel robot: geometry, poses, inverse and forward kinematics.

numpy/scipy math, the per-call solvers compiled by numba (``_compiled``); SI units (metres, radians) throughout;
geometry files are millimetres and degrees. numba and the solvers load at the first solve, scipy at the first
conversion that needs it (``_kernels``): a process that only builds, pickles and reads poses and geometries
imports neither.
"""

from ._errors import (
    ForwardKinematicsDiverged,
    GeometryError,
    KinematicsError,
    PoseError,
    UnreachablePose,
    format_apart,
)
from ._forward import FKSolution, crank_tips, forward
from ._geometry import ARMS, Geometry
from ._inverse import IKSolution, inverse, inverse_batch
from ._jacobian import (
    condition_number,
    condition_numbers,
    inverse_batch_conditioned,
    inverse_displaced_conditioned,
    jacobian,
    well_conditioned,
)
from ._pose import Pose, rotation_from_rpy, rotations_from_rpy

__all__ = [
    "ARMS",
    "FKSolution",
    "ForwardKinematicsDiverged",
    "Geometry",
    "GeometryError",
    "IKSolution",
    "KinematicsError",
    "Pose",
    "PoseError",
    "UnreachablePose",
    "condition_number",
    "condition_numbers",
    "crank_tips",
    "format_apart",
    "forward",
    "inverse",
    "inverse_batch",
    "inverse_batch_conditioned",
    "inverse_displaced_conditioned",
    "jacobian",
    "rotation_from_rpy",
    "rotations_from_rpy",
    "well_conditioned",
]
