"""Inverse kinematics of the rigid pose (deflections zero) and prescribed tip paths."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from . import _validate as V
from .model import Arm

__all__ = ["TipPoint", "inverse_kinematics", "joint_path"]


@dataclass(frozen=True)
class TipPoint:
    """A tip position (x, y) [m] for a start or goal given in the plane.

    elbow: 'nearest' (the inverse-kinematics branch closest to the other end's joint angles,
    or to zero), 'up' or 'down' (two-link arms: sign of theta_2 positive / negative)."""

    x: float
    y: float
    elbow: str = "nearest"

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", V.finite_scalar(self.x, "TipPoint.x"))
        object.__setattr__(self, "y", V.finite_scalar(self.y, "TipPoint.y"))
        if self.elbow not in ("nearest", "up", "down"):
            raise ValueError(f"TipPoint.elbow must be 'nearest', 'up' or 'down', got {self.elbow!r}")


def _wrap_near(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Shift angles by multiples of 2 pi to lie nearest to ref."""
    return ref + (q - ref + np.pi) % (2 * np.pi) - np.pi


def inverse_kinematics(arm: Arm, point: Sequence[float], elbow: str = "nearest",
                       q_guess: Sequence[float] | None = None, name: str = "tip point") -> np.ndarray:
    """Joint angles [rad] that put the rigid pose's tip at `point` [m].

    One link: the unique angle; two links: closed form, branch by `elbow` ('up': theta_2 > 0,
    'down': theta_2 < 0, 'nearest': closest to q_guess); more links: damped least squares from
    q_guess (the minimum-change solution). Raises ValueError naming `name` when the point is
    out of reach."""
    p = V.array(point, name, (2,))
    n = arm.n_links
    L = np.array([l.length for l in arm.links])
    q0 = np.zeros(n) if q_guess is None else V.array(q_guess, "q_guess", (n,))
    r = float(np.hypot(*p))
    reach_hi, reach_lo = L.sum(), max(0.0, 2 * L.max() - L.sum())
    if r > reach_hi * (1 + 1e-12) or r < reach_lo * (1 - 1e-12):
        raise ValueError(f"{name} ({p[0]:.6g}, {p[1]:.6g}) m is out of reach: its distance from the base "
                         f"{r:.6g} m must be in [{reach_lo:.6g}, {reach_hi:.6g}] m")
    if n == 1:
        return _wrap_near(np.array([np.arctan2(p[1], p[0])]), q0)
    if n == 2:
        c2 = np.clip((r * r - L[0] ** 2 - L[1] ** 2) / (2 * L[0] * L[1]), -1.0, 1.0)
        sols = []
        for sgn in (1.0, -1.0):
            t2 = sgn * np.arccos(c2)
            t1 = np.arctan2(p[1], p[0]) - np.arctan2(L[1] * np.sin(t2), L[0] + L[1] * np.cos(t2))
            sols.append(_wrap_near(np.array([t1, t2]), q0))
        if elbow == "up":
            return sols[0]
        if elbow == "down":
            return sols[1]
        return min(sols, key=lambda q: float(np.abs(q - q0).sum()))
    # n >= 3: damped least squares on the rigid kinematics.
    q = q0.copy()
    z = np.zeros(arm.n_coordinates)
    for _ in range(200):
        z[:n] = q
        err = p - arm.tip_position(z)
        if np.linalg.norm(err) < 1e-13 * max(1.0, reach_hi):
            return q
        J = arm.tip_jacobian(z)[:, :n]
        lam = 1e-6 * reach_hi ** 2
        q = q + J.T @ np.linalg.solve(J @ J.T + lam * np.eye(2), err)
    raise ValueError(f"{name}: inverse kinematics did not converge from q_guess {q0.tolist()}")


def joint_path(arm: Arm, tip_path: Callable[[np.ndarray], np.ndarray] | np.ndarray, t: np.ndarray,
               q_start: np.ndarray) -> np.ndarray:
    """Joint angles (len(t), n) [rad] following a prescribed tip path by inverse kinematics,
    continued branch-wise from q_start. tip_path: callable t [s] -> (len(t), 2) [m], or an
    array of tip points (len(t), 2)."""
    pts = np.asarray(tip_path(t) if callable(tip_path) else tip_path, dtype=float)
    pts = V.array(pts, "path", (len(t), 2))
    q = np.empty((len(t), arm.n_links))
    prev = q_start
    for k in range(len(t)):  # IK continuation: inherently sequential, done once per problem
        prev = inverse_kinematics(arm, pts[k], "nearest", prev, name=f"path point at t = {t[k]:.6g} s")
        q[k] = prev
    return q
