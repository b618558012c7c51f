// Transition recursion tests (docs/method.md §3): the condensed form's X0, gamma and alpha
// equal the sparse form's dynamics rows with the states eliminated, and the LPs assembled in
// both forms give every constraint the same value at the same torques and payload.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "flexdlcc/lp_assembly.hpp"
#include "flexdlcc/transition.hpp"
#include "test_util.hpp"

using namespace flexdlcc;
using namespace flexdlcc_test;

namespace {

std::vector<DiscreteMap> maps() {
  DiscreteMap rk4_linear = make_map(Scheme::RK4, 2, 0.004);
  rk4_linear.torque = TorqueShape::Linear;
  return {make_map(Scheme::RK4, 2, 0.004), make_map(Scheme::Trapezoid, 2, 0.004),
          make_map(Scheme::Euler, 3, 0.002), rk4_linear};
}

// Every family of rows on: motor bounds, joint and speed bounds, deflections, the tip polygon
// (grid and sub-steps), a given path, jumps of the step, torque-step costs, the final state.
LpSettings full_settings(const ArmModel& model, const Linearisation& lin, LpForm form, bool elastic) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  LpSettings s;
  s.form = form;
  s.K1 = Vec::Constant(n, 4.0);
  s.K2 = Vec::LinSpaced(n, 0.3, 0.7);
  s.q_lo = Vec::Constant(n, -2.0);
  s.q_hi = Vec::Constant(n, 2.5);
  s.qd_max = Vec::Constant(n, 3.0);
  s.delta_max = Vec::Constant(n1 - n, 0.05);
  s.d_max = 0.02;
  s.polygon_sides = 6;
  s.q_path = lin.Xs.topRows(n);
  s.eps_path = 1e-3;
  s.Delta_jump = Vec::Constant(n, 0.1);
  s.step_cost = Vec::Constant(n, 0.5);
  s.X_final = lin.Xs.col(lin.m);
  s.final_tol = Vec::Constant(2 * n1, 1e-3);
  s.Delta_T = Vec::Constant(n, 0.25);
  s.elastic = elastic;
  return s;
}

}  // namespace

// Eliminating X(2..m+1) from the sparse rows X(j+1) - Psi_x X(j) - Psi_p p = Psi_j (a dense
// solve of the assembled block-bidiagonal system, not the recursion) gives
// X(j+1) = X0(j+1) + gamma_m(j+1) m_p + gamma_I(j+1) I_p + alpha(j+1) T.
TEST(Transition, EqualsTheSparseRowsEliminated) {
  const ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 5;
  for (const DiscreteMap& map : maps())
    for (double off : {0.0, 0.05}) {
      SCOPED_TRACE(scheme_name(map.scheme) + (map.linear_torque() ? " linear" : "") + ", off trajectory " + std::to_string(off));
      const Linearisation lin = linearised_iterate(model, map, m, 21, off);
      const Transition tr = transition_recursion(lin);
      LpSettings s = full_settings(model, lin, LpForm::Sparse, false);
      const LpData lp = assemble_lp(model, lin, s, nullptr);
      const int K = lp.torque_nodes, nd = ns * m;
      ASSERT_EQ(tr.torque_nodes(), K);
      // The dynamics rows come first.
      for (int r = 0; r < nd; ++r) ASSERT_EQ(lp.row_group[r], static_cast<int>(RowGroup::Dynamics));
      const Mat D = Mat(lp.A).topRows(nd);
      const Vec b = lp.row_lower.head(nd);
      ASSERT_TRUE(b == lp.row_upper.head(nd));
      // They involve the states, m_p, I_p and the torques only.
      const int n_par = lp.col_zeta;  // [m_p, I_p, T]
      auto max_abs = [](const Mat& M) { return M.size() ? M.cwiseAbs().maxCoeff() : 0.0; };
      EXPECT_EQ(max_abs(D.middleCols(n_par, lp.col_X - n_par)), 0.0);
      EXPECT_EQ(max_abs(D.rightCols(lp.n_col - lp.col_X - nd)), 0.0);
      const Mat DX = D.middleCols(lp.col_X, nd);
      Mat rhs(nd, 1 + n_par);
      rhs.col(0) = b;
      rhs.rightCols(n_par) = -D.leftCols(n_par);
      const Mat E = DX.fullPivLu().solve(rhs);  // stacked X(2..m+1): [X0, d/d[m_p, I_p, T]]
      ASSERT_TRUE(E.allFinite());
      ASSERT_LE((DX * E - rhs).lpNorm<Eigen::Infinity>(), 1e-12 * rhs.lpNorm<Eigen::Infinity>());

      EXPECT_TRUE(tr.X0.col(0) == lin.Xs.col(0));
      EXPECT_EQ(tr.gamma_m.col(0).cwiseAbs().maxCoeff(), 0.0);
      EXPECT_EQ(tr.gamma_I.col(0).cwiseAbs().maxCoeff(), 0.0);
      EXPECT_EQ(tr.alpha[0].cols(), 0);
      for (int j = 1; j <= m; ++j) {
        SCOPED_TRACE("state column " + std::to_string(j));
        const auto Ej = E.middleRows(ns * (j - 1), ns);
        EXPECT_TRUE(vec_close(tr.X0.col(j), Ej.col(0), 1e-12));
        EXPECT_TRUE(vec_close(tr.gamma_m.col(j), Ej.col(1 + lp.col_mp), 1e-11));
        EXPECT_TRUE(vec_close(tr.gamma_I.col(j), Ej.col(1 + lp.col_Ip), 1e-11));
        const int feed = tr.nodes_feeding(j);
        ASSERT_EQ(tr.alpha[j].cols(), n * feed);
        const Mat alpha_elim = Ej.middleCols(1 + lp.col_T, n * K);
        EXPECT_TRUE(columns_close(tr.alpha[j], alpha_elim.leftCols(n * feed), 1e-11));
        // No dependence on the torque nodes after those feeding X(j+1) (causality).
        if (feed < K) {
          EXPECT_LE(alpha_elim.rightCols(n * (K - feed)).lpNorm<Eigen::Infinity>(),
                    1e-13 * std::max(1.0, alpha_elim.lpNorm<Eigen::Infinity>()));
        }
      }
    }
}

// The condensed and the sparse LP at the same (T, m_p, I_p), the sparse one's states those of
// the linearised map: the same rows in the same order (less the dynamics rows), each with the
// same slack to its bounds.
TEST(Transition, CondensedAndSparseLpRowsAgree) {
  const ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 5;
  for (const DiscreteMap& map : maps())
    for (bool elastic : {false, true}) {
      SCOPED_TRACE(scheme_name(map.scheme) + (map.linear_torque() ? " linear" : "") + (elastic ? ", elastic" : ""));
      const Linearisation lin = linearised_iterate(model, map, m, 23, 0.02);
      const Transition tr = transition_recursion(lin);
      const LpData sp = assemble_lp(model, lin, full_settings(model, lin, LpForm::Sparse, elastic), nullptr);
      const LpData cd = assemble_lp(model, lin, full_settings(model, lin, LpForm::Condensed, elastic), &tr);
      const int nd = ns * m;
      ASSERT_EQ(sp.n_row, cd.n_row + nd);
      for (int r = 0; r < cd.n_row; ++r) ASSERT_EQ(sp.row_group[nd + r], cd.row_group[r]) << "row " << r;
      for (int g = 0; g < static_cast<int>(RowGroup::Count); ++g)
        if (g != static_cast<int>(RowGroup::Dynamics)) {
          EXPECT_TRUE(std::count(cd.row_group.begin(), cd.row_group.end(), g) > 0)
              << "no row of " << row_group_name(static_cast<RowGroup>(g));
        }

      std::mt19937 rng(29);
      Mat T = lin.T;
      for (int i = 0; i < T.cols(); ++i) T.col(i) += random_vec(n, rng, 0.2);
      const double mp = lin.payload.mass + 0.05, Ip = lin.payload.inertia;  // I_p is not optimised
      const Mat X = linearised_states(lin, T, mp, Ip);
      // Points with the same torques, payload and slacks; the sparse one with the states.
      Vec xs = Vec::Zero(sp.n_col), xc = Vec::Zero(cd.n_col);
      auto fill = [&](Vec& x, const LpData& lp) {
        x[lp.col_mp] = mp;
        x[lp.col_Ip] = Ip;
        for (int i = 0; i < T.cols(); ++i) x.segment(lp.col_T + n * i, n) = T.col(i);
        for (int g = 0; g < 4; ++g) x[lp.col_zeta + g] = 1e-3 * (g + 1);
        for (int e = 0; lp.col_elastic >= 0 && e < kElasticColumns; ++e) x[lp.col_elastic + e] = 0.01 * (e + 1);
        for (int c = 0; c < n * lp.torque_nodes; ++c) x[lp.col_step + c] = 0.1 + 0.01 * c;
      };
      fill(xs, sp);
      fill(xc, cd);
      for (int j = 1; j <= m; ++j) xs.segment(sp.col_X + ns * (j - 1), ns) = X.col(j);
      const Vec As = sp.A * xs, Ac = cd.A * xc;
      const Vec scale = sp.A.cwiseAbs() * xs.cwiseAbs();
      for (int r = 0; r < nd; ++r) EXPECT_LE(std::abs(As[r] - sp.row_lower[r]), 1e-13 * (scale[r] + std::abs(sp.row_lower[r])));
      int compared = 0;
      for (int r = 0; r < cd.n_row; ++r) {
        const int q = nd + r;
        auto finite_abs = [](double v) { return std::isfinite(v) ? std::abs(v) : 0.0; };
        const double tol = 1e-11 * (1 + scale[q] + finite_abs(sp.row_lower[q]) + finite_abs(sp.row_upper[q]));
        ASSERT_EQ(std::isfinite(sp.row_lower[q]), std::isfinite(cd.row_lower[r])) << "row " << r;
        ASSERT_EQ(std::isfinite(sp.row_upper[q]), std::isfinite(cd.row_upper[r])) << "row " << r;
        const std::string what = std::string(row_group_name(static_cast<RowGroup>(cd.row_group[r]))) +
                                 " row " + std::to_string(r);
        if (std::isfinite(cd.row_lower[r])) {
          EXPECT_NEAR(As[q] - sp.row_lower[q], Ac[r] - cd.row_lower[r], tol) << what;
          ++compared;
        }
        if (std::isfinite(cd.row_upper[r])) {
          EXPECT_NEAR(sp.row_upper[q] - As[q], cd.row_upper[r] - Ac[r], tol) << what;
          ++compared;
        }
      }
      EXPECT_GE(compared, cd.n_row);
      // The final-state rows: their slack is X_f + tol + scale zeta - X(m+1), with the
      // linearised map's X(m+1).
      const LpSettings s = full_settings(model, lin, LpForm::Condensed, elastic);
      int k = 0;
      for (int r = 0; r < cd.n_row; ++r) {
        const int g = cd.row_group[r] - static_cast<int>(RowGroup::FinalPosition);
        if (g < 0 || g > 3 || !std::isfinite(cd.row_upper[r])) continue;
        const int qi = k++;  // state index: the upper rows come one per imposed component, in order
        const double expect = s.X_final[qi] + s.final_tol[qi] + s.slack_scale[g] * xc[cd.col_zeta + g] - X(qi, m);
        EXPECT_NEAR(cd.row_upper[r] - Ac[r], expect, 1e-11 * (1 + std::abs(X(qi, m)))) << "final row " << qi;
      }
      EXPECT_EQ(k, ns);
    }
}
