// LP assembly tests (docs/method.md §4): the column layout, the sparse form's dynamics rows
// against the linearised and the nonlinear map, the motor-bound rows at the grid points and
// the interior sub-steps, and the torque-step rows of step_cost.
#include <cmath>
#include <string>
#include <vector>

#include "flexdlcc/lp_assembly.hpp"
#include "test_util.hpp"

using namespace flexdlcc;
using namespace flexdlcc_test;

namespace {

// Held torque (RK4) and torque linear between nodes (trapezoid), two sub-steps each so that
// the interior sub-step rows are there.
// Held and linear torque (rk4 with linear torque shares the trapezoid's column layout).
std::vector<DiscreteMap> maps() {
  DiscreteMap rk4_linear = make_map(Scheme::RK4, 2, 0.004);
  rk4_linear.torque = TorqueShape::Linear;
  return {make_map(Scheme::RK4, 2, 0.004), make_map(Scheme::Trapezoid, 2, 0.004), rk4_linear};
}

std::string label(const DiscreteMap& map) {
  return scheme_name(map.scheme) + (map.linear_torque() ? ", linear torque" : ", held torque");
}

// Motor bounds on, every optional bound off, the final state imposed with a tolerance.
LpSettings base_settings(const ArmModel& model, LpForm form) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  LpSettings s;
  s.form = form;
  s.K1 = Vec::Constant(n, 4.0);
  s.K2 = Vec::LinSpaced(n, 0.3, 0.7);
  s.q_lo = Vec::Constant(n, -kInf);
  s.q_hi = Vec::Constant(n, kInf);
  s.qd_max = Vec::Constant(n, kInf);
  s.delta_max = Vec::Constant(n1 - n, kInf);
  s.X_final = Vec::Zero(2 * n1);
  s.final_tol = Vec::Constant(2 * n1, 1e-2);
  s.Delta_T = Vec::Constant(n, 0.25);
  return s;
}

// The LP point of torques T, payload (mp, Ip) and (sparse form) states X(2..m+1); slacks 0.
Vec lp_point(const LpData& lp, const Mat& T, double mp, double Ip, const Mat* X = nullptr) {
  Vec x = Vec::Zero(lp.n_col);
  x[lp.col_mp] = mp;
  x[lp.col_Ip] = Ip;
  for (int i = 0; i < T.cols(); ++i) x.segment(lp.col_T + T.rows() * i, T.rows()) = T.col(i);
  if (lp.col_X >= 0 && X != nullptr)
    for (int j = 1; j < X->cols(); ++j) x.segment(lp.col_X + X->rows() * (j - 1), X->rows()) = X->col(j);
  return x;
}

std::vector<int> rows_of(const LpData& lp, RowGroup g) {
  std::vector<int> r;
  for (int i = 0; i < lp.n_row; ++i)
    if (lp.row_group[i] == static_cast<int>(g)) r.push_back(i);
  return r;
}

// Residual of the dynamics rows A x - b (2n1 m), and the scale |A| |x| + |b| of each row.
void dynamics_residual(const LpData& lp, const Vec& x, Vec& res, Vec& scale) {
  const std::vector<int> rows = rows_of(lp, RowGroup::Dynamics);
  const Vec Ax = lp.A * x;
  const Vec absAx = lp.A.cwiseAbs() * x.cwiseAbs();
  res.resize(rows.size());
  scale.resize(rows.size());
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const int r = rows[k];
    EXPECT_EQ(lp.row_lower[r], lp.row_upper[r]) << "dynamics row " << r << " is not an equality";
    res[k] = Ax[r] - lp.row_lower[r];
    scale[k] = absAx[r] + std::abs(lp.row_lower[r]);
  }
}

// A random step of the torques and the payload about the iterate.
struct Step {
  Mat dT;
  double dm, dI;
};
Step random_step(const Linearisation& lin, unsigned seed) {
  std::mt19937 rng(seed);
  Step st;
  st.dT.resize(lin.T.rows(), lin.T.cols());
  for (int i = 0; i < lin.T.cols(); ++i) st.dT.col(i) = random_vec(lin.n, rng, 0.2);
  st.dm = 0.05;
  st.dI = 0.001;
  return st;
}

}  // namespace

TEST(LpAssembly, ColumnLayout) {
  const ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 4;
  for (const DiscreteMap& map : maps()) {
    SCOPED_TRACE(label(map));
    const Linearisation lin = linearised_iterate(model, map, m, 3);
    const Transition tr = transition_recursion(lin);
    const int K = map.linear_torque() ? m + 1 : m;
    for (LpForm form : {LpForm::Sparse, LpForm::Condensed})
      for (bool elastic : {false, true})
        for (bool step : {false, true}) {
          SCOPED_TRACE(std::string(form == LpForm::Sparse ? "sparse" : "condensed") +
                       (elastic ? ", elastic" : "") + (step ? ", step_cost" : ""));
          LpSettings s = base_settings(model, form);
          s.elastic = elastic;
          s.optimise_inertia = true;
          s.w_I = 2.0;
          if (step) s.step_cost = (Vec(n) << 0.0, 1.5).finished();  // joint 0 free, joint 1 paid
          const LpData lp = assemble_lp(model, lin, s, &tr);
          EXPECT_EQ(lp.torque_nodes, K);
          EXPECT_EQ(lp.col_mp, 0);
          EXPECT_EQ(lp.col_Ip, 1);
          EXPECT_EQ(lp.col_T, 2);
          EXPECT_EQ(lp.col_zeta, 2 + n * K);
          int next = lp.col_zeta + 4;
          if (form == LpForm::Sparse) {
            EXPECT_EQ(lp.col_X, next);
            next += ns * m;
          } else {
            EXPECT_EQ(lp.col_X, -1);
          }
          EXPECT_EQ(lp.col_elastic, elastic ? next : -1);
          if (elastic) next += kElasticColumns;
          EXPECT_EQ(lp.col_step, step ? next : -1);
          if (step) next += n * K;
          EXPECT_EQ(lp.n_col, next);
          ASSERT_EQ(lp.A.cols(), lp.n_col);
          ASSERT_EQ(lp.cost.size(), lp.n_col);
          ASSERT_EQ(lp.A.rows(), lp.n_row);
          ASSERT_EQ(static_cast<int>(lp.row_group.size()), lp.n_row);

          // Objective: maximise m_p + w_I I_p - rho sum zeta (HiGHS minimises the cost).
          EXPECT_EQ(lp.cost[lp.col_mp], -1.0);
          EXPECT_EQ(lp.cost[lp.col_Ip], -s.w_I);
          for (int g = 0; g < 4; ++g) {
            EXPECT_EQ(lp.cost[lp.col_zeta + g], s.rho);
            EXPECT_EQ(lp.col_lower[lp.col_zeta + g], 0.0);
          }
          // Move limits: |T - T^k| <= Delta_T, |m_p - m_p^k| <= Delta_m.
          for (int i = 0; i < K; ++i)
            for (int a = 0; a < n; ++a) {
              const int c = lp.col_T + n * i + a;
              EXPECT_EQ(lp.cost[c], 0.0);
              EXPECT_DOUBLE_EQ(lp.col_lower[c], lin.T(a, i) - s.Delta_T[a]);
              EXPECT_DOUBLE_EQ(lp.col_upper[c], lin.T(a, i) + s.Delta_T[a]);
            }
          for (int c = lp.col_X; c >= 0 && c < lp.col_X + ns * m; ++c) {
            EXPECT_EQ(lp.cost[c], 0.0);
            EXPECT_EQ(lp.col_lower[c], -kInf);
            EXPECT_EQ(lp.col_upper[c], kInf);
          }

          // Elastic slacks: column TorqueSpeed + g enters rows of family g only (Path: the last).
          for (int e = 0; elastic && e < kElasticColumns; ++e) {
            const int c = lp.col_elastic + e;
            EXPECT_EQ(lp.cost[c], s.rho);
            EXPECT_EQ(lp.col_lower[c], 0.0);
            const int family = e == kElasticColumns - 1 ? static_cast<int>(RowGroup::Path) : e;
            for (Eigen::SparseMatrix<double, Eigen::ColMajor, int>::InnerIterator it(lp.A, c); it; ++it)
              EXPECT_EQ(lp.row_group[it.row()], family) << "elastic column " << e << ", row " << it.row();
          }
          // The motor bounds are a path family: each has its slack in elastic mode.
          if (elastic) {
            EXPECT_GT(lp.A.col(lp.col_elastic + static_cast<int>(RowGroup::TorqueSpeed)).nonZeros(), 0);
          }

          // Torque steps: one column s(i, a) >= 0 per torque node at cost step_cost[a], with the
          // two rows T - s <= T^k and T + s >= T^k. At T = T^k + d, s = |d| one of them is
          // active and the other has slack 2|d|; s < |d| breaks one.
          if (step) {
            const std::vector<int> rows = rows_of(lp, RowGroup::MoveLimit);
            ASSERT_EQ(static_cast<int>(rows.size()), 2 * n * K);
            std::mt19937 rng(11);
            Mat d(n, K);
            for (int i = 0; i < K; ++i) d.col(i) = random_vec(n, rng, 0.1);
            const Mat T = lin.T + d;
            Vec x = lp_point(lp, T, lin.payload.mass, lin.payload.inertia);
            for (int i = 0; i < K; ++i)
              for (int a = 0; a < n; ++a) {
                const int c = lp.col_step + n * i + a;
                EXPECT_EQ(lp.cost[c], s.step_cost[a]);
                EXPECT_EQ(lp.col_lower[c], 0.0);
                EXPECT_EQ(lp.col_upper[c], kInf);
                EXPECT_EQ(lp.A.col(c).nonZeros(), 2);
                x[c] = std::abs(d(a, i));
              }
            const Vec Ax = lp.A * x;
            const Eigen::SparseMatrix<double, Eigen::RowMajor, int> Ar = lp.A;
            for (int i = 0; i < K; ++i)
              for (int a = 0; a < n; ++a) {
                const int r1 = rows[2 * (n * i + a)], r2 = r1 + 1;
                SCOPED_TRACE("node " + std::to_string(i) + ", joint " + std::to_string(a));
                ASSERT_EQ(r2, rows[2 * (n * i + a) + 1]);
                EXPECT_EQ(Ar.row(r1).nonZeros(), 2);
                EXPECT_EQ(Ar.row(r2).nonZeros(), 2);
                EXPECT_EQ(lp.row_lower[r1], -kInf);
                EXPECT_DOUBLE_EQ(lp.row_upper[r1], lin.T(a, i));
                EXPECT_DOUBLE_EQ(lp.row_lower[r2], lin.T(a, i));
                EXPECT_EQ(lp.row_upper[r2], kInf);
                EXPECT_NEAR(Ax[r1], T(a, i) - std::abs(d(a, i)), 1e-14);
                EXPECT_NEAR(Ax[r2], T(a, i) + std::abs(d(a, i)), 1e-14);
                EXPECT_NEAR(std::min(lp.row_upper[r1] - Ax[r1], Ax[r2] - lp.row_lower[r2]), 0.0, 1e-14);
              }
          }
        }
  }
}

// x = (T^k + dT, m_p^k + dm, I_p^k + dI) with the states of the linearised map meets every
// dynamics row to round-off; the motor-bound rows then evaluate to T + K2 qdot, at the grid
// points and (linearised) at the interior sub-steps.
TEST(LpAssembly, DynamicsRowsEqualTheLinearisedMap) {
  const ArmModel model(two_link_params());
  const int n = model.n_links(), n1 = model.n_coordinates(), ns = model.n_state(), m = 4;
  for (const DiscreteMap& map : maps())
    for (double off : {0.0, 0.05}) {
      SCOPED_TRACE(label(map) + ", off trajectory " + std::to_string(off));
      const bool linear = map.linear_torque();
      const Linearisation lin = linearised_iterate(model, map, m, 5, off);
      const LpSettings s = base_settings(model, LpForm::Sparse);
      const LpData lp = assemble_lp(model, lin, s, nullptr);
      ASSERT_EQ(static_cast<int>(rows_of(lp, RowGroup::Dynamics).size()), ns * m);
      const Step st = random_step(lin, 7);
      const Mat T = lin.T + st.dT;
      const double mp = lin.payload.mass + st.dm, Ip = lin.payload.inertia + st.dI;
      const Mat X = linearised_states(lin, T, mp, Ip);
      const Vec x = lp_point(lp, T, mp, Ip, &X);
      Vec res, scale;
      dynamics_residual(lp, x, res, scale);
      for (int k = 0; k < res.size(); ++k) EXPECT_LE(std::abs(res[k]), 1e-13 * scale[k]) << "dynamics row " << k;
      // Not a trivial pass: the step moves the states, and a state off by a little breaks its row.
      EXPECT_GT((X - lin.Xs).rightCols(1).lpNorm<Eigen::Infinity>(), 1e-3);
      Vec x_bad = x;
      x_bad[lp.col_X + ns * (m - 1) + n1] += 1e-6;
      dynamics_residual(lp, x_bad, res, scale);
      EXPECT_GT(res.lpNorm<Eigen::Infinity>(), 1e-7);

      // Motor bounds -K1 <= T + K2 qdot <= K1: the row value A x less the constant the
      // assembly moved into the bounds (their midpoint) is T + K2 qdot.
      std::vector<double> expected;
      for (int i = 0; i < lp.torque_nodes; ++i)
        for (int a = 0; a < n; ++a) {
          expected.push_back(T(a, i) + s.K2[a] * X(n1 + a, i));
          if (!linear) expected.push_back(T(a, i) + s.K2[a] * X(n1 + a, i + 1));
        }
      const int w = lin.sub_width(), np = lin.np();
      for (int j = 0; j < m; ++j) {
        const Vec dp = interval_params(lin, T, j, mp, Ip) -
                       interval_params(lin, lin.T, j, lin.payload.mass, lin.payload.inertia);
        for (int q = 0; q < lin.interior_substeps(); ++q) {
          const Vec xs = lin.sub_x.col(j).segment(w * q, w) +
                         lin.sub_Jx.block(w * q, ns * j, w, ns) * (X.col(j) - lin.Xs.col(j)) +
                         lin.sub_Jp.block(w * q, np * j, w, np) * dp;
          const double lam = double(q + 1) / map.n_sub;
          for (int a = 0; a < n; ++a) {
            const double Tq = linear ? (1 - lam) * T(a, j) + lam * T(a, j + 1) : T(a, j);
            expected.push_back(Tq + s.K2[a] * xs[n1 + a]);  // xs = [z, thetadot]
          }
        }
      }
      const std::vector<int> rows = rows_of(lp, RowGroup::TorqueSpeed);
      ASSERT_EQ(rows.size(), expected.size());
      const Vec Ax = lp.A * x;
      for (std::size_t k = 0; k < rows.size(); ++k) {
        const int r = rows[k];
        EXPECT_NEAR(lp.row_upper[r] - lp.row_lower[r], 2 * s.K1[0], 1e-12);
        EXPECT_NEAR(Ax[r] - 0.5 * (lp.row_lower[r] + lp.row_upper[r]), expected[k], 1e-12 * (1 + std::abs(expected[k])))
            << "motor row " << k;
      }
    }
}

// The dynamics rows against the nonlinear map: with the states of the rollout under the step
// t d, the residual is the map's second-order remainder, O(t^2) (a wrong Jacobian or a wrong
// sign in the rows leaves O(t)). The same test on a linearisation with one Jacobian entry of
// the wrong sign must fail.
TEST(LpAssembly, DynamicsRowsLineariseTheNonlinearMap) {
  const ArmModel model(two_link_params());
  const int m = 4;
  for (const DiscreteMap& map : maps()) {
    SCOPED_TRACE(label(map));
    const Linearisation lin = linearised_iterate(model, map, m, 9);
    const Step st = random_step(lin, 13);
    // max |A x(t) - b| / max |X(t) - X^k| for the rollout's states under the step t d.
    auto relative_residual = [&](const Linearisation& L, double t) {
      const LpData lp = assemble_lp(model, L, base_settings(model, LpForm::Sparse), nullptr);
      const Mat T = lin.T + t * st.dT;
      const Payload pl{lin.payload.mass + t * st.dm, lin.payload.inertia + t * st.dI};
      const Mat X = rollout(model, map, lin.Xs.col(0), T, pl, m);
      Vec res, scale;
      dynamics_residual(lp, lp_point(lp, T, pl.mass, pl.inertia, &X), res, scale);
      return res.lpNorm<Eigen::Infinity>() / (X - lin.Xs).lpNorm<Eigen::Infinity>();
    };
    const double t = 1e-2;
    const double r1 = relative_residual(lin, t), r2 = relative_residual(lin, t / 2);
    EXPECT_LT(r1, 1e-2);
    EXPECT_NEAR(r1 / r2, 2.0, 0.3);  // relative residual O(t): the residual is O(t^2)

    // One entry of dF/dT of the wrong sign (the largest of interval 1): the residual becomes
    // first order in the step.
    Linearisation bad = lin;
    const int np = lin.np();
    Eigen::Index r, c;
    bad.Psi_p.block(0, np, bad.Psi_p.rows(), lin.n).cwiseAbs().maxCoeff(&r, &c);
    bad.Psi_p(r, np + c) *= -1;
    const double b1 = relative_residual(bad, t), b2 = relative_residual(bad, t / 2);
    EXPECT_GT(b1, 10 * r1);
    EXPECT_LT(b1 / b2, 1.5);
  }
}

// Final rows with weights w_q (LpSettings::final_weight): |w_q (X_q - X_f,q)| <= tol_q + scale zeta.
// Each row is the unweighted one with its state part and its offset from the tolerance times w_q.
TEST(LpAssembly, FinalRowsCarryTheirWeights) {
  const ArmModel model(two_link_params());
  const int ns = model.n_state(), m = 4;
  std::mt19937 rng(41);
  for (const DiscreteMap& map : maps()) {
    SCOPED_TRACE(label(map));
    const Linearisation lin = linearised_iterate(model, map, m, 3);
    const Transition tr = transition_recursion(lin);
    for (LpForm form : {LpForm::Sparse, LpForm::Condensed}) {
      LpSettings plain = base_settings(model, form);
      plain.X_final = random_vec(ns, rng, 0.3);
      LpSettings weighted = plain;
      weighted.final_weight = random_vec(ns, rng, 1.0).cwiseAbs() + Vec::Constant(ns, 0.5);
      const LpData a = assemble_lp(model, lin, plain, &tr), b = assemble_lp(model, lin, weighted, &tr);
      ASSERT_EQ(a.n_row, b.n_row);
      for (RowGroup g : {RowGroup::FinalPosition, RowGroup::FinalVelocity, RowGroup::FinalDeflection,
                         RowGroup::FinalDeflectionRate}) {
        const std::vector<int> ra = rows_of(a, g), rb = rows_of(b, g);
        ASSERT_EQ(ra.size(), rb.size());
        ASSERT_FALSE(ra.empty());
        for (std::size_t k = 0; k < ra.size(); ++k) {
          // Rows come in pairs per component q, in the order of the state.
          const int q = [&] {
            const int n = model.n_links(), n1 = model.n_coordinates(), i = static_cast<int>(k / 2);
            switch (g) {
              case RowGroup::FinalPosition: return i;
              case RowGroup::FinalDeflection: return n + i;
              case RowGroup::FinalVelocity: return n1 + i;
              default: return n1 + n + i;
            }
          }();
          const double w = weighted.final_weight[q], tol = plain.final_tol[q];
          const Eigen::RowVectorXd rowa = Mat(a.A).row(ra[k]), rowb = Mat(b.A).row(rb[k]);
          for (int c = 0; c < a.n_col; ++c) {
            const bool slack = c >= a.col_zeta && c < a.col_zeta + 4;
            EXPECT_NEAR(rowb[c], slack ? rowa[c] : w * rowa[c], 1e-12 * (1 + std::abs(rowa[c]))) << "column " << c;
          }
          if (std::isfinite(a.row_upper[ra[k]]))
            EXPECT_NEAR(b.row_upper[rb[k]] - tol, w * (a.row_upper[ra[k]] - tol), 1e-12 * (1 + std::abs(b.row_upper[rb[k]])));
          if (std::isfinite(a.row_lower[ra[k]]))
            EXPECT_NEAR(b.row_lower[rb[k]] + tol, w * (a.row_lower[ra[k]] + tol), 1e-12 * (1 + std::abs(b.row_lower[rb[k]])));
        }
      }
      LpSettings bad = weighted;
      bad.final_weight[0] = 0.0;
      EXPECT_THROW(assemble_lp(model, lin, bad, &tr), std::invalid_argument);
    }
  }
}
