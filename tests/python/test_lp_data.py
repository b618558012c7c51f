"""LpData, the assembled LP as the bindings hand it over: read-only views into the C++ arrays
(no copies), the column layout's helpers, and the LP's own prediction of the final state
agreeing between the sparse and the condensed form."""
import numpy as np
import pytest
import scipy.sparse.linalg as spla

from flexdlcc import _core, cases
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.subproblem import lp_settings


@pytest.fixture(scope="module")
def about_an_iterate():
    p = cases.paper_two_link(set_points=8)
    T = initial_torques(p, "smooth")
    X = p.rollout(T, 0.05, 0.0)
    return p, T, X, p.linearise(X, T, 0.05, 0.0)


def _lp(p, lin, form):
    s = lp_settings(p, SolverOptions(form=form))
    return _core.assemble_lp(p.arm.core, lin, s, lin.transition() if form == "condensed" else None)


def test_arrays_are_read_only_views_that_keep_the_lp_alive(about_an_iterate):
    p, T, X, lin = about_an_iterate
    lp = _lp(p, lin, "sparse")
    upper = lp.row_upper
    assert not upper.flags.writeable and not lp.a_value.flags.writeable
    with pytest.raises(ValueError):
        upper[0] = 0.0
    # two reads are the same memory, and the scipy matrix is built over it
    assert np.shares_memory(lp.row_upper, upper)
    A = lp.A
    assert np.shares_memory(A.data, lp.a_value) and np.shares_memory(A.indices, lp.a_index)
    assert A.shape == (lp.n_row, lp.n_col) and A.nnz == len(lp.a_value)
    expected = upper.copy()
    del lp
    import gc
    gc.collect()
    np.testing.assert_array_equal(upper, expected)  # the view holds its LpData


def test_column_helpers_read_the_layout(about_an_iterate):
    p, T, X, lin = about_an_iterate
    lp = _lp(p, lin, "sparse")
    x = np.arange(lp.n_col, dtype=float)
    K, n = p.torque_nodes, p.arm.n_links
    np.testing.assert_array_equal(lp.torques(x), x[lp.col_T:lp.col_T + n * K].reshape(K, n))
    assert lp.payload(x) == (x[lp.col_mp], x[lp.col_Ip])
    np.testing.assert_array_equal(lp.predicted_final_state(x), x[lp.col_X + p.arm.n_state * (p.set_points - 1):
                                                                  lp.col_X + p.arm.n_state * p.set_points])
    with pytest.raises(ValueError, match="shape"):
        lp.torques(x[:-1])


def test_sparse_and_condensed_forms_predict_the_same_final_state(about_an_iterate):
    """For the same torques and payload, X(m+1) from the sparse form's dynamics rows (solved
    for its state columns) equals the condensed form's recursion, and both equal the rollout
    at the iterate itself."""
    p, T, X, lin = about_an_iterate
    sparse, condensed = _lp(p, lin, "sparse"), _lp(p, lin, "condensed")
    rng = np.random.default_rng(4)
    T_new = T + 0.02 * p.K1 * rng.standard_normal(T.shape)
    mp = 0.07
    xc = np.zeros(condensed.n_col)
    xc[condensed.col_T:condensed.col_T + T.size], xc[condensed.col_mp] = T_new.ravel(), mp
    xs = np.zeros(sparse.n_col)
    xs[sparse.col_T:sparse.col_T + T.size], xs[sparse.col_mp] = T_new.ravel(), mp
    dyn = sparse.row_group == list(_core.ROW_GROUPS).index("dynamics")
    A = sparse.A.tocsr()[dyn]
    states = np.arange(sparse.col_X, sparse.col_X + p.arm.n_state * p.set_points)
    others = np.setdiff1d(np.arange(sparse.n_col), states)
    xs[states] = spla.spsolve(A[:, states].tocsc(), sparse.row_lower[dyn] - A[:, others] @ xs[others])
    np.testing.assert_allclose(sparse.predicted_final_state(xs), condensed.predicted_final_state(xc),
                               rtol=1e-9, atol=1e-11)
    at_iterate = np.zeros(condensed.n_col)
    at_iterate[condensed.col_T:condensed.col_T + T.size], at_iterate[condensed.col_mp] = T.ravel(), 0.05
    np.testing.assert_allclose(condensed.predicted_final_state(at_iterate), X[-1], atol=1e-12)


def test_with_bounds_copies(about_an_iterate):
    p, T, X, lin = about_an_iterate
    lp = _lp(p, lin, "sparse")
    before = lp.row_upper.copy()
    tight = lp.with_bounds(row_upper=0.5 * before)
    np.testing.assert_array_equal(lp.row_upper, before)
    np.testing.assert_array_equal(tight.row_upper, 0.5 * before)
    np.testing.assert_array_equal(tight.row_lower, lp.row_lower)
    assert tight.n_row == lp.n_row and not np.shares_memory(tight.a_value, lp.a_value)
    with pytest.raises(ValueError, match="row_upper"):
        lp.with_bounds(row_upper=before[:-1])
