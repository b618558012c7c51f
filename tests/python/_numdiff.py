"""The one finite-difference helper of the Python tests.

Fourth-order central differences (points -2, -1, 1, 2; truncation error O(h^4)): a
derivative of a function of one variable, a directional derivative and a Jacobian, each
built on the same stencil. The second difference for curvature (test_second_order) is a
different quantity and stays where it is used.
"""
from __future__ import annotations

import numpy as np

STENCIL = ((-2, 1 / 12), (-1, -8 / 12), (1, 8 / 12), (2, -1 / 12))  # (offset, weight)


def derivative(fun, t, h):
    """d fun / dt at the scalar t (fun may return an array)."""
    return sum(w * np.asarray(fun(t + k * h)) for k, w in STENCIL) / h


def directional(fun, x, d, h):
    """d/de fun(x + e d) at e = 0."""
    x, d = np.asarray(x, float), np.asarray(d, float)
    return derivative(lambda e: fun(x + e * d), 0.0, h)


def jacobian(fun, x, h):
    """Jacobian of fun at x, column j with step h[j] (a scalar h: the same for all) ->
    (len(fun(x)), len(x))."""
    x = np.asarray(x, float)
    h = np.broadcast_to(np.asarray(h, float), x.shape)
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = 1.0
        cols.append(np.atleast_1d(directional(fun, x, e, h[j])))
    return np.array(cols).T
