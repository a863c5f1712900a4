"""Kinematics per call on a smooth 500 Hz path, against scipy.optimize.root baselines run in the same process.

- forward: warm-started from the previous tick's pose, vs ``scipy.optimize.root`` on the same six rod-length
  residuals (in x, y, z, roll, pitch, yaw) from the same seed;
- inverse, closed form and warm Newton (seeded with the previous tick's joints), vs ``scipy.optimize.root`` on
  each arm's three equations, arm by arm, from the same seed (what the paper did with Mathematica's FindRoot);
- inverse_batch over the whole path, per pose, vs the same root baseline;
- planning: ``service.trajectory.plan`` for a short and a long move, vs checking the same path sample by sample
  (``Trajectory.sample`` and ``condition_number`` per sample, as plan() did before it was vectorised);
- the conditioning check alone: ``well_conditioned`` (a compiled Cholesky certificate per pose) vs the condition
  numbers themselves (eigenvalues of every pose) on the same samples; and the path check as ``plan`` makes it,
  ``inverse_batch_conditioned`` (closed form and certificate in one compiled pass), vs ``inverse_batch`` followed by
  the condition numbers.

Absolute times depend on the machine; the ratios are what to compare between runs. A missed target is printed;
the run fails only if a baseline and ours disagree.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Run as `python bench/kinematics.py`, this file's directory is first on sys.path and its name would shadow
# the kinematics package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
from scipy.optimize import root  # noqa: E402

from kinematics import (  # noqa: E402
    Geometry,
    Pose,
    condition_number,
    condition_numbers,
    forward,
    inverse,
    inverse_batch,
    inverse_batch_conditioned,
    rotation_from_rpy,
    well_conditioned,
)
from service.trajectory import MotionLimits, Trajectory, plan  # noqa: E402

RATE_HZ = 500
DURATION_S = 1.0
REPEATS = 5
SLICE_S = 0.02
TARGETS = {"forward": 20.0, "inverse warm Newton": 30.0, "inverse closed form": 50.0, "inverse_batch": 500.0}


def smooth_path(geometry: Geometry) -> np.ndarray:
    """(N, 6) poses at 500 Hz: every coordinate a slow sine about home, a few mm and degrees."""
    times = np.arange(0.0, DURATION_S, 1.0 / RATE_HZ)
    amplitude = np.array([0.012, 0.010, 0.008, *np.radians([4.0, 3.0, 5.0])])
    frequency = np.array([0.5, 0.7, 0.9, 1.1, 0.6, 0.8])
    path: np.ndarray = geometry.home.xyzrpy() + amplitude * np.sin(2.0 * math.pi * np.outer(times, frequency))
    return path


def interleaved(runs: dict[str, Callable[[], Any]], rounds: int = REPEATS) -> dict[str, float]:
    """Fastest time of each run over ``rounds`` rounds that take turns, seconds.

    Taking turns gives ours and the baseline the same chances of a quiet moment on a shared machine, so
    their ratio does not drift with the load as it would if each were timed in its own stretch.
    """
    # Each turn warms its run up and repeats it for at least SLICE_S, so that a short run is timed with its
    # own data in the caches rather than straight after the baseline has churned through its own.
    inner = {}
    for name, run in runs.items():
        start = time.perf_counter()
        run()
        inner[name] = max(1, math.ceil(SLICE_S / max(time.perf_counter() - start, 1e-9)))
    best = dict.fromkeys(runs, math.inf)
    for _ in range(rounds):
        for name, run in runs.items():
            run()
            start = time.perf_counter()
            for _ in range(inner[name]):
                run()
            best[name] = min(best[name], (time.perf_counter() - start) / inner[name])
    return best


# ---------------------------------------------------------------------------------------------- baselines


def fk_residual(geometry: Geometry, tips: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The residual forward() solves, (|W_i − C_i|² − l2²)/2 for the six rods, as a function of xyzrpy."""
    half_rod_sq = 0.5 * geometry.rod_length**2

    def residual(q: np.ndarray) -> np.ndarray:
        rel = geometry.platform_joints @ rotation_from_rpy(*q[3:]).T + q[:3] - tips
        result: np.ndarray = 0.5 * (rel * rel).sum(axis=1) - half_rod_sq
        return result

    return residual


def crank_tips(geometry: Geometry, theta: np.ndarray) -> np.ndarray:
    tips: np.ndarray = (geometry.drive_positions + (geometry.crank_length * np.cos(theta))[:, None] * geometry.crank_u)
    tips[:, 2] += geometry.crank_length * np.sin(theta)
    return tips


def root_forward(geometry: Geometry, theta: np.ndarray, seed: np.ndarray) -> np.ndarray:
    result = root(fk_residual(geometry, crank_tips(geometry, theta)), seed, tol=1e-13)
    solution: np.ndarray = result.x
    return solution


def root_inverse(geometry: Geometry, pose: Pose, seed: np.ndarray) -> np.ndarray:
    """Arm by arm: the rod end of the issue's equation minus the platform joint, in θ1, θ2, θ3."""
    joints_base = pose.position + geometry.platform_joints @ pose.rotation.T
    solution = np.empty((6, 3))
    for arm in range(6):
        d, u, v = geometry.drive_positions[arm], geometry.crank_u[arm], geometry.crank_v[arm]
        l1, l2 = float(geometry.crank_length[arm]), float(geometry.rod_length[arm])
        target = joints_base[arm] - d
        a, b, c = float(target @ u), float(target @ v), float(target[2])

        def residual(t: np.ndarray, a: float = a, b: float = b, c: float = c, l1: float = l1,
                     l2: float = l2) -> list[float]:
            t1, t2, t3 = t
            return [l1 * math.cos(t1) + l2 * math.cos(t1 + t2) * math.cos(t3) - a,
                    l2 * math.sin(t3) - b,
                    l1 * math.sin(t1) + l2 * math.sin(t1 + t2) * math.cos(t3) - c]

        solution[arm] = root(residual, seed[arm], tol=1e-13).x
    return solution


# ---------------------------------------------------------------------------------------------- kinematics


def kinematics_rows(geometry: Geometry) -> list[tuple[str, float, float]]:
    path = smooth_path(geometry)
    poses = [Pose.from_xyzrpy(*row) for row in path]
    joints = [inverse(geometry, pose).joints for pose in poses]
    seeds = [joints[0], *joints[:-1]]  # the previous tick's joints
    pose_seeds = [path[0], *path[:-1]]
    seed_poses = [poses[0], *poses[:-1]]
    thetas = [j[:, 0].copy() for j in joints]
    count = len(poses)

    # Same answers first: a fast wrong answer is no result.
    for i in range(0, count, 50):
        np.testing.assert_allclose(root_inverse(geometry, poses[i], seeds[i]), joints[i], atol=1e-9)
        np.testing.assert_allclose(root_forward(geometry, thetas[i], pose_seeds[i]), path[i], atol=1e-9)
        np.testing.assert_allclose(forward(geometry, thetas[i], seed_poses[i]).pose.xyzrpy(), path[i], atol=1e-10)

    def run_forward() -> None:
        for theta, seed in zip(thetas, seed_poses, strict=True):
            forward(geometry, theta, seed)

    def run_root_forward() -> None:
        for theta, seed in zip(thetas, pose_seeds, strict=True):
            root_forward(geometry, theta, seed)

    def run_closed() -> None:
        for pose in poses:
            inverse(geometry, pose)

    def run_warm() -> None:
        for pose, seed in zip(poses, seeds, strict=True):
            inverse(geometry, pose, seed)

    def run_root_inverse() -> None:
        for pose, seed in zip(poses, seeds, strict=True):
            root_inverse(geometry, pose, seed)

    def run_batch() -> None:
        inverse_batch(geometry, path)

    per_call = 1e6 / count
    best = interleaved({
        "forward": run_forward, "root forward": run_root_forward, "closed": run_closed, "warm": run_warm,
        "root inverse": run_root_inverse, "batch": run_batch,
    })
    return [
        ("forward", best["forward"] * per_call, best["root forward"] * per_call),
        ("inverse closed form", best["closed"] * per_call, best["root inverse"] * per_call),
        ("inverse warm Newton", best["warm"] * per_call, best["root inverse"] * per_call),
        ("inverse_batch", best["batch"] * per_call, best["root inverse"] * per_call),
    ]


# ---------------------------------------------------------------------------------------------- planning


def check_sample_by_sample(geometry: Geometry, trajectory: Trajectory, step: float = 0.005) -> None:
    """What plan() did per check before it was vectorised: sample, batch IK, condition number per sample."""
    count = max(math.ceil(trajectory.duration / step), 1)
    times = np.linspace(0.0, trajectory.duration, count + 1)
    poses = [*(trajectory.sample(float(t)).pose for t in times[:-1]), trajectory.goal]
    [trajectory.path_parameter(float(t)) for t in times]
    inverse_batch(geometry, np.stack([pose.xyzrpy() for pose in poses]))
    for pose in poses:
        condition_number(geometry, pose)


def planning_rows(geometry: Geometry) -> list[tuple[str, float, float]]:
    limits = MotionLimits()
    home = geometry.home
    x, y, z, roll, pitch, yaw = home.xyzrpy().tolist()
    short = Pose.from_xyzrpy(x + 0.005, y, z, roll, pitch, yaw)
    long = Pose.from_xyzrpy(x + 0.020, y - 0.015, z, roll + math.radians(8.0), pitch, yaw)
    moves: dict[str, tuple[Pose, float | None]] = {
        "plan 5 mm": (short, None),
        "plan 25 mm + 8°": (long, None),
        "plan 25 mm + 8° in 2 s": (long, 2.0),
    }
    rows = []
    for name, (goal, duration) in moves.items():
        trajectory = plan(geometry, home, goal, limits, duration=duration)
        best = interleaved({
            "ours": lambda goal=goal, duration=duration: plan(geometry, home, goal, limits, duration=duration),
            "baseline": lambda trajectory=trajectory: check_sample_by_sample(geometry, trajectory),
        }, rounds=10)
        ours, baseline = best["ours"], best["baseline"]
        rows.append((f"{name} ({trajectory.duration:.2f} s)", 1e6 * ours, 1e6 * baseline))
    return rows


def conditioning_row(geometry: Geometry) -> tuple[int, float, float, float, float]:
    """The planner's conditioning check on the 25 mm + 8° move's samples: `well_conditioned` against the
    numbers themselves (`condition_numbers` ≤ bound, the eigenvalues of every pose), answers compared first."""
    home = geometry.home
    x, y, z, roll, pitch, yaw = home.xyzrpy().tolist()
    goal = Pose.from_xyzrpy(x + 0.020, y - 0.015, z, roll + math.radians(8.0), pitch, yaw)
    trajectory = plan(geometry, home, goal, MotionLimits())
    times = np.linspace(0.0, trajectory.duration, math.ceil(trajectory.duration / 0.005) + 1)
    poses = np.stack([trajectory.sample(float(t)).pose.xyzrpy() for t in times])
    joints, _ = inverse_batch(geometry, poses)
    bound = MotionLimits().max_condition
    if not np.array_equal(well_conditioned(geometry, poses, bound, joints),
                          condition_numbers(geometry, poses, joints) <= bound):
        raise AssertionError("well_conditioned disagrees with condition_numbers")
    if not np.array_equal(inverse_batch_conditioned(geometry, poses, bound)[2],
                          condition_numbers(geometry, poses, joints) <= bound):
        raise AssertionError("inverse_batch_conditioned disagrees with condition_numbers")

    def separately() -> None:
        found, _ = inverse_batch(geometry, poses)
        condition_numbers(geometry, poses, found) <= bound  # noqa: B015 (the work is the point)

    best = interleaved({
        "ours": lambda: well_conditioned(geometry, poses, bound, joints),
        "baseline": lambda: condition_numbers(geometry, poses, joints) <= bound,
        "fused": lambda: inverse_batch_conditioned(geometry, poses, bound),
        "separately": separately,
    }, rounds=10)
    return len(poses), 1e6 * best["ours"], 1e6 * best["baseline"], 1e6 * best["fused"], 1e6 * best["separately"]


def main() -> int:
    geometry = Geometry.default()
    rows = kinematics_rows(geometry)
    planning = planning_rows(geometry)
    conditioning = conditioning_row(geometry)
    print(f"{'operation':<34} {'ours µs':>10} {'baseline µs':>12} {'ratio':>8} {'target':>8}")
    failed = []
    for name, ours, baseline in rows:
        ratio = baseline / ours
        target = TARGETS[name]
        mark = "" if ratio >= target else "  MISSED"
        if mark:
            failed.append(name)
        print(f"{name:<34} {ours:>10.2f} {baseline:>12.1f} {ratio:>7.0f}× {target:>7.0f}×{mark}")
    print("baseline: scipy.optimize.root from the same seed (FK: same residual; IK: per arm)")
    print()
    print(f"{'planning (whole plan() call)':<34} {'ours µs':>10} {'per-sample':>12} {'ratio':>8}")
    for name, ours, baseline in planning:
        print(f"{name:<34} {ours:>10.0f} {baseline:>12.0f} {baseline / ours:>7.1f}×")
    print("per-sample: the same path's check alone, sampled and conditioned one pose at a time")
    count, ours, baseline, fused, separately = conditioning
    print(f"{f'conditioning check, {count} poses':<34} {ours:>10.0f} {baseline:>12.0f} {baseline / ours:>7.1f}×")
    print(f"{f'IK + conditioning, {count} poses':<34} {fused:>10.0f} {separately:>12.0f} {separately / fused:>7.1f}×")
    print("baseline: condition_numbers() <= max_condition, the eigenvalues of every pose (after inverse_batch)")
    if failed:
        # Reported, not fatal: `make bench` runs every benchmark and the figures are worth having anyway.
        print(f"targets missed: {', '.join(failed)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
