"""The l1 merit of a trajectory (docs/method.md §5): payload minus rho times the scaled
final-state slacks and the violation of the LP's hard rows by the nonlinear rollout."""
from __future__ import annotations

from typing import Any

import numpy as np

from ..problem import Problem
from .options import SolverOptions

__all__ = ["Merit"]

class Merit:
    """Nonlinear measures of a trajectory: the l1 merit and its parts."""

    def __init__(self, problem: Problem, opt: SolverOptions) -> None:
        self.p = problem
        self.opt = opt
        n, n1 = problem.arm.n_links, problem.arm.n_coordinates
        self.n, self.n1 = n, n1
        self.tol = opt.lp_tolerance_fraction * problem.tolerance_vector()
        self.weight = problem.final_weights()
        g = np.concatenate([np.zeros(n), np.full(n1 - n, 2), np.ones(n), np.full(n1 - n, 3)]).astype(int)
        self.group = g
        self.scale = np.asarray(opt.slack_scale)[g]
        self.w_I = problem.inertia_weight or 0.0

    def final_slacks(self, X: np.ndarray) -> np.ndarray:
        """The four scaled slacks the final state needs (zeta of the LP)."""
        e = np.maximum(self.weight * np.abs(X[-1] - self.p.X_final) - self.tol, 0.0) / self.scale
        return np.array([e[self.group == k].max() if np.any(self.group == k) else 0.0 for k in range(4)])

    def substep_points(self, points: int) -> np.ndarray:
        """Interior sub-step indices k (1..n_sub-1) of each interval where the LP imposes a
        bound with `points` points per interval (the assembly's evenly spread stride)."""
        S = self.p.n_sub_used - 1
        if points <= 0 or S <= 0:
            return np.zeros(0, dtype=int)
        stride = max(1, (S + points - 1) // points)
        return np.arange(stride, S + 1, stride)

    def substep_values(self, T: np.ndarray, mp: float, Ip: float, values: Any = None) -> np.ndarray:
        """The discrete map's interior sub-step values [z, thetadot] (m, n_sub - 1, n1 + n)
        under torques T [N m] and payload mp [kg]: those of `values`, the rollout_values
        Linearisation of that trajectory when the caller has it, else rolled out here."""
        if values is None:
            _, values = self.p.rollout_values(T, mp, Ip)
        return values.substep_values.reshape(self.p.set_points, self.p.n_sub_used - 1, self.n1 + self.n)

    def path_violation(self, X: np.ndarray, T: np.ndarray, mp: float, Ip: float,
                       values: Any = None) -> float:
        """Scaled violation of the LP's hard constraints by the nonlinear trajectory, at the
        grid points and at the sub-step points where the LP imposes the motor bounds and the
        tip polygon (a step whose sub-steps break a bound the LP holds would be accepted and
        then leave the next LP infeasible inside its move limits). values: the trajectory's
        rollout_values Linearisation, for its sub-steps (None: rolled out here)."""
        p, n, n1, opt = self.p, self.n, self.n1, self.opt
        v = 0.0
        qd = X[:, n1:n1 + n]
        ns = p.n_sub_used
        k_torque = self.substep_points(ns if opt.substep_points is None else opt.substep_points) if p.torque_limits else []
        k_tip = self.substep_points(opt.tip_substep_points) if p.d_max is not None and n1 > n else []
        substeps = self.substep_values(T, mp, Ip, values) if len(k_torque) or len(k_tip) else None
        if p.torque_limits:
            if p.linear_torque:
                viol = np.abs(T + p.K2 * qd) - p.K1
            else:
                viol = np.maximum(np.abs(T + p.K2 * qd[:-1]), np.abs(T + p.K2 * qd[1:])) - p.K1
            v_T = float(np.maximum(viol / p.K1, 0.0).max())
            if len(k_torque):
                qd_s = substeps[:, k_torque - 1, n1:n1 + n]  # (m, points, n)
                if p.linear_torque:
                    lam = (k_torque / ns)[None, :, None]
                    tau = (1 - lam) * T[:-1, None, :] + lam * T[1:, None, :]
                else:
                    tau = T[:, None, :]
                v_T = max(v_T, float(np.maximum((np.abs(tau + p.K2 * qd_s) - p.K1) / p.K1, 0.0).max()))
            v += v_T
        q = X[1:, :n]
        v += float(np.maximum(np.maximum(p.q_lower - q, q - p.q_upper), 0.0).max())
        if np.any(np.isfinite(p.qd_max)):
            v += float(np.maximum(np.abs(qd[1:]) - p.qd_max, 0.0).max())
        if np.any(np.isfinite(p.delta_max)):
            v += float(np.maximum(np.abs(X[1:, n:n1]) - p.delta_max, 0.0).max() / 1e-3)
        if p.d_max is not None and n1 > n:
            Xd = X
            if len(k_tip):  # the sub-steps' coordinates z (the tip depends on no speed)
                z = substeps[:, k_tip - 1, :n1].reshape(-1, n1)
                Xd = np.vstack([X, np.hstack([z, np.zeros_like(z)])])
            v += self.tip_violation(Xd)
        if p.q_path is not None:
            v += float(np.maximum(np.abs(X[1:, :n] - p.q_path[1:]) - p.eps_path, 0.0).max())
        return v

    def tip_violation(self, X: np.ndarray) -> float:
        """The largest violation of the LP's tip polygon along the states X (K, 2 n1), in units
        of d_max: max over the sides of n_side . (tip - rigid tip) - apothem, the polygon of
        polygon_sides sides inscribed in the d_max circle, as the LP's rows hold it. (The
        circle itself, which the verification judges, would let an iterate between the two
        count as feasible where the LP's rows are broken: the LP's model and the merit would
        then disagree at the iterate itself, and in elastic mode every ratio tends to 0 as the
        step shrinks; paper case, d_max 0.02 m: the trust region collapsed in elastic mode.)"""
        p = self.p
        tip, rigid = p.arm.tip_paths(X)
        angle = 2 * np.pi * np.arange(p.polygon_sides) / p.polygon_sides
        reach = (tip - rigid) @ np.vstack([np.cos(angle), np.sin(angle)])
        apothem = p.d_max * np.cos(np.pi / p.polygon_sides)
        return float(np.maximum(reach.max(axis=1) - apothem, 0.0).max() / p.d_max)

    def merit(self, X: np.ndarray, T: np.ndarray, mp: float, Ip: float,
              values: Any = None) -> tuple[float, float]:
        """(The l1 merit, the largest scaled final-state slack) of the trajectory X under T, mp,
        Ip (values: its rollout_values Linearisation, see path_violation)."""
        slack = self.final_slacks(X)
        # Violations below slack_tol count as met, like the LP's own feasibility tolerance: an
        # active bound that the rollout breaks by 1e-8 would otherwise keep rejecting steps
        # that gain 1e-7 kg until the trust region collapses (given path, paper arm).
        viol = float(slack.sum()) + max(self.path_violation(X, T, mp, Ip, values) - self.opt.slack_tol, 0.0)
        return mp + self.w_I * Ip - self.opt.rho * viol, float(slack.max())

    def breaks_rows(self, X: np.ndarray, mp: float, Ip: float, merit: float) -> bool:
        """Whether the trajectory whose merit is `merit` breaks the LP's hard rows by more than
        slack_tol: read off the merit (its part beyond the final-state slacks), without the
        sub-step rollout that path_violation makes."""
        slack = float(self.final_slacks(X).sum())
        excess = (mp + self.w_I * Ip - merit) / self.opt.rho - slack
        return excess > 1e-12 * (1.0 + slack)
