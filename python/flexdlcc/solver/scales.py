"""Scales of a problem that steer the iteration: the rough capacity that sizes the payload
move limit, the payload cap, and whether an arm has light hubs."""
from __future__ import annotations

import numpy as np

from ..problem import Problem

__all__ = ["payload_scale", "payload_cap", "light_hubs", "PAYLOAD_CAP_FACTOR", "LIGHT_HUB_FRACTION"]

def payload_scale(problem: Problem) -> float:
    """Rough capacity [kg]: per joint, the rigid bang-bang payload of its reach."""
    L = np.array([l.length for l in problem.arm.links])
    reach = np.cumsum(L[::-1])[::-1]
    dq = np.maximum(np.abs(problem.q_goal - problem.q_start), 0.1)
    T = problem.t_final - problem.t_start
    est = problem.K1 * T * T / (4 * dq * reach ** 2)
    return float(max(est.min(), 1e-3))


PAYLOAD_CAP_FACTOR = 1e3


def payload_cap(problem: Problem) -> float:
    """Upper bound on the LP's payload [kg]: the problem's own bound (payload_max, SLCC), and
    PAYLOAD_CAP_FACTOR x the rigid bang-bang estimate (payload_scale). The l1 merit penalises
    a bounded violation (the arm cannot miss its goal by more than the whole motion) and
    rewards the payload without bound, so far from feasibility an ILP could otherwise climb to payloads
    no motor moves (measured: 8.6e8 kg on the paper arm with d_max = 0.02 m). A payload_max
    given by the user replaces the factor."""
    if problem.payload_max is not None:
        return float(problem.payload_bound)
    return float(min(problem.payload_bound, PAYLOAD_CAP_FACTOR * payload_scale(problem)))


#: A hub is light below this fraction of its link's own inertia about the joint (mu L^3 / 3).
#: Measured on the paper arm with added rotor inertia: at 0.2 the ILP alone converged to a
#: verified 0.48 kg; at 0.06 and below it stalled at small payloads or lost the end state.
LIGHT_HUB_FRACTION = 0.1


def light_hubs(problem: Problem) -> bool:
    """Some flexible link's hub inertia is below LIGHT_HUB_FRACTION of the link's own inertia
    about its joint: the arm has fast link-pivoting modes that every torque step rings."""
    return any(l.modes > 0 and l.hub_inertia < LIGHT_HUB_FRACTION * l.mass_per_length * l.length ** 3 / 3
               for l in problem.arm.links)
