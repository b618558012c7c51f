// Discretisation tests (docs/method.md §2): the three interval maps, their Jacobians, rollout,
// linearise (threaded), the continuous simulator's energy conservation and accuracy.
#include <cmath>
#include <stdexcept>
#include <tuple>
#include <vector>

#include "test_util.hpp"

using namespace flexdlcc;
using namespace flexdlcc_test;

namespace {

const Payload kPl{0.3, 0.004};

Vec step(const ArmModel& model, const DiscreteMap& map, const Vec& X, const Vec& Ta, const Vec& Tb,
         const Payload& pl, IntervalJacobian* J = nullptr) {
  DynamicsData data(model);
  Vec out(model.n_state());
  interval_map(model, data, map, X, Ta, Tb, pl, out, J);
  return out;
}

Vec f_of(const ArmModel& m, const Vec& X, const Vec& tau, const Payload& pl) {
  DynamicsData d(m);
  Vec Xd(m.n_state());
  state_derivative(m, d, X, tau, pl, Xd);
  return Xd;
}

double energy(const ArmModel& m, const Vec& X, const Payload& pl) {
  return kinetic_energy(m, X, pl) + potential_energy(m, X.head(m.n_coordinates()), pl);
}

// A moderate state of an arm: joint angles and rates O(1), deflections O(1 cm).
Vec test_state(const ArmModel& m, unsigned seed) {
  std::mt19937 rng(seed);
  return random_state(m, rng, 0.01, 1.0);
}

// Interval length with h w_max = hw for one sub-step.
double omega_for(const ArmModel& m, const Vec& X, double hw) {
  return hw / max_natural_frequency(m, X.head(m.n_coordinates()), kPl);
}

std::string name(Scheme s) { return scheme_name(s); }

// Two links with two modes each (n1 = 6), hubs, damping and gravity: the arm of the
// collocation schemes' own Jacobian tests.
ArmParams two_link_two_mode_params() {
  ArmParams a;
  a.links.push_back(link(0.8, 0.9, 40.0, 2, 0.5, 0.01, 0.02));
  a.links.push_back(link(0.6, 0.6, 20.0, 2, 0.3, 0.005, 0.01));
  a.tip_mass = 0.2;
  a.tip_inertia = 0.003;
  a.gravity = Vec2(0.7, -9.81);
  return a;
}

}  // namespace

TEST(Scheme, NamesRoundTripAndRejectUnknown) {
  for (Scheme s : {Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3})
    EXPECT_EQ(scheme_from_string(scheme_name(s)), s);
  EXPECT_EQ(scheme_name(Scheme::Gauss2), "gauss2");
  EXPECT_EQ(scheme_name(Scheme::Radau3), "radau3");
  EXPECT_FALSE(torque_is_linear(Scheme::Gauss2));
  EXPECT_FALSE(torque_is_linear(Scheme::Radau3));
  EXPECT_TRUE(is_collocation(Scheme::Gauss2) && is_collocation(Scheme::Radau3));
  EXPECT_FALSE(is_collocation(Scheme::RK4) || is_collocation(Scheme::Trapezoid) || is_collocation(Scheme::Euler));
  EXPECT_THROW(butcher_tableau(Scheme::RK4), std::invalid_argument);
  EXPECT_EQ(scheme_name(Scheme::Euler), "euler");
  EXPECT_EQ(scheme_name(Scheme::RK4), "rk4");
  EXPECT_EQ(scheme_name(Scheme::Trapezoid), "trapezoid");
  EXPECT_THROW(scheme_from_string("RK4x"), std::invalid_argument);
  EXPECT_THROW(scheme_from_string(""), std::invalid_argument);
  EXPECT_TRUE(torque_is_linear(Scheme::Trapezoid));
  EXPECT_FALSE(torque_is_linear(Scheme::RK4));
  EXPECT_FALSE(torque_is_linear(Scheme::Euler));
  DiscreteMap m = make_map(Scheme::Trapezoid, 1, 0.1);
  EXPECT_EQ(m.torque_params(3), 6);
  m.scheme = Scheme::RK4;
  EXPECT_EQ(m.torque_params(3), 3);
}

// ---------------------------------------------------------------------------------------
// Jacobians of every scheme against central differences of the map itself.

class IntervalJacobians : public ::testing::TestWithParam<std::tuple<Scheme, int, int, TorqueShape>> {};

TEST_P(IntervalJacobians, MatchCentralDifferences) {
  const Scheme scheme = std::get<0>(GetParam());
  const int n_sub = std::get<1>(GetParam());
  const bool three = std::get<2>(GetParam()) == 1;
  ArmModel model(three ? three_link_params() : two_link_params());
  const int n = model.n_links(), ns = model.n_state(), n1 = model.n_coordinates();
  const Vec X = test_state(model, 31 + n_sub);
  const Vec Ta = Vec::LinSpaced(n, 0.4, -0.3), Tb = Vec::LinSpaced(n, -0.2, 0.5);
  // One sub-step with h w_max = 1: inside RK4's stability region, a fair Newton start.
  DiscreteMap map = make_map(scheme, n_sub, n_sub * omega_for(model, X, 1.0));
  map.torque = std::get<3>(GetParam());
  IntervalJacobian J;
  const Vec Xn = step(model, map, X, Ta, Tb, kPl, &J);
  EXPECT_TRUE(vec_close(Xn, step(model, map, X, Ta, Tb, kPl), 0.0)) << "with and without Jacobian";
  const int np = map.torque_params(n) + 2;
  ASSERT_EQ(J.Px.rows(), ns);
  ASSERT_EQ(J.Px.cols(), ns);
  ASSERT_EQ(J.Pp.rows(), ns);
  ASSERT_EQ(J.Pp.cols(), np);

  Vec sx = Vec::Constant(ns, 1e-4);
  sx.segment(n, n1 - n).setConstant(1e-5);
  const Mat Px_fd = fd_jacobian([&](const Vec& Y) { return step(model, map, Y, Ta, Tb, kPl); }, X, sx);
  EXPECT_TRUE(columns_close(J.Px, Px_fd, 1e-7));

  // Parameters p = [T(j) (, T(j+1)), m_p, I_p].
  const bool lin = map.linear_torque();
  Vec p(np);
  p.head(n) = Ta;
  if (lin) p.segment(n, n) = Tb;
  p[np - 2] = kPl.mass;
  p[np - 1] = kPl.inertia;
  auto F = [&](const Vec& q) {
    Vec ta = q.head(n), tb = lin ? Vec(q.segment(n, n)) : Tb;
    return step(model, map, X, ta, tb, Payload{q[np - 2], q[np - 1]});
  };
  Vec sp = Vec::Constant(np, 1e-3);
  sp[np - 1] = 2e-5;
  const Mat Pp_fd = fd_jacobian(F, p, sp);
  EXPECT_TRUE(columns_close(J.Pp, Pp_fd, 1e-7));
  // Held torque: T(j+1) must not matter.
  if (!lin) {
    EXPECT_EQ(step(model, map, X, Ta, 3 * Tb, kPl), Xn);
  }
}

INSTANTIATE_TEST_SUITE_P(
    AllSchemes, IntervalJacobians,
    ::testing::Combine(::testing::Values(Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3),
                       ::testing::Values(1, 2),
                       ::testing::Values(0, 1), ::testing::Values(TorqueShape::Held, TorqueShape::Linear)),
    [](const ::testing::TestParamInfo<std::tuple<Scheme, int, int, TorqueShape>>& info) {
      return name(std::get<0>(info.param)) + "_nsub" + std::to_string(std::get<1>(info.param)) +
             (std::get<2>(info.param) ? "_three_link" : "_two_link") +
             (std::get<3>(info.param) == TorqueShape::Linear ? "_linear_torque" : "_held_torque");
    });

// ---------------------------------------------------------------------------------------
// Each scheme is the formula docs/method.md §2.1 names (not merely self-consistent).

TEST(IntervalMap, EulerIsExplicitEulerSubSteps) {
  ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), n1 = model.n_coordinates();
  const Vec X = test_state(model, 41), Ta = Vec::LinSpaced(n, 0.3, -0.1), Tb = Vec::Constant(n, 9.0);
  const double Om = 0.004;
  IntervalJacobian J;
  const Vec X1 = step(model, make_map(Scheme::Euler, 1, Om), X, Ta, Tb, kPl, &J);
  EXPECT_TRUE(vec_close(X1, X + Om * f_of(model, X, Ta, kPl), 1e-15));
  // Paper eq. 4-6: Psi_x = I + Omega f_X, Psi_T = Omega f_T, Psi_m = Omega f_m.
  DynamicsData d(model);
  Vec Xd(ns), fm(ns), fI(ns);
  Mat fX(ns, ns), fT(ns, n);
  state_derivative_jacobians(model, d, X, Ta, kPl, Xd, fX, fT, fm, fI);
  EXPECT_TRUE(columns_close(J.Px, Mat::Identity(ns, ns) + Om * fX, 1e-15, 1e-3));
  Mat Pp(ns, n + 2);
  Pp << Om * fT, Om * fm, Om * fI;
  EXPECT_TRUE(columns_close(J.Pp, Pp, 1e-15, 1e-3));
  // Two sub-steps of Omega/2.
  const Vec Xh = X + 0.5 * Om * f_of(model, X, Ta, kPl);
  const Vec X2 = Xh + 0.5 * Om * f_of(model, Xh, Ta, kPl);
  EXPECT_TRUE(vec_close(step(model, make_map(Scheme::Euler, 2, Om), X, Ta, Tb, kPl), X2, 1e-15));
  (void)n1;
}

TEST(IntervalMap, RK4IsClassicalRungeKutta) {
  ArmModel model(three_link_params());
  const int n = model.n_links();
  const Vec X = test_state(model, 42), Ta = Vec::LinSpaced(n, -0.2, 0.3), Tb = Vec::Constant(n, -7.0);
  const double Om = 0.006;
  auto rk4 = [&](const Vec& Y, double h) {
    const Vec k1 = f_of(model, Y, Ta, kPl), k2 = f_of(model, Y + 0.5 * h * k1, Ta, kPl),
              k3 = f_of(model, Y + 0.5 * h * k2, Ta, kPl), k4 = f_of(model, Y + h * k3, Ta, kPl);
    return Vec(Y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4));
  };
  EXPECT_TRUE(vec_close(step(model, make_map(Scheme::RK4, 1, Om), X, Ta, Tb, kPl), rk4(X, Om), 1e-14));
  EXPECT_TRUE(vec_close(step(model, make_map(Scheme::RK4, 3, Om), X, Ta, Tb, kPl),
                        rk4(rk4(rk4(X, Om / 3), Om / 3), Om / 3), 1e-14));
}

TEST(IntervalMap, TrapezoidSatisfiesImplicitRuleWithLinearTorque) {
  ArmModel model(two_link_params());
  const int n = model.n_links();
  const Vec X = test_state(model, 43), Ta = Vec::LinSpaced(n, 0.5, -0.4), Tb = Vec::LinSpaced(n, -0.3, 0.6);
  const double Om = omega_for(model, X, 1.5);
  const Vec X1 = step(model, make_map(Scheme::Trapezoid, 1, Om), X, Ta, Tb, kPl);
  // Paper eq. 38: X+ = X + Omega/2 (f(X, T(j)) + f(X+, T(j+1))), solved to 1e-12.
  const Vec resid = X1 - X - 0.5 * Om * (f_of(model, X, Ta, kPl) + f_of(model, X1, Tb, kPl));
  EXPECT_LE(resid.lpNorm<Eigen::Infinity>(), 1e-12 * (1 + X1.lpNorm<Eigen::Infinity>()));
  EXPECT_GT((X1 - X).lpNorm<Eigen::Infinity>(), 1e-3);  // it moved
  // Two sub-steps: torque linear in time, so the middle node carries (T(j) + T(j+1)) / 2.
  const Vec Tm = 0.5 * (Ta + Tb);
  const DiscreteMap half = make_map(Scheme::Trapezoid, 1, Om / 2);
  const Vec X2 = step(model, half, step(model, half, X, Ta, Tm, kPl), Tm, Tb, kPl);
  EXPECT_TRUE(vec_close(step(model, make_map(Scheme::Trapezoid, 2, Om), X, Ta, Tb, kPl), X2, 1e-12));
}

TEST(IntervalMap, ConvergenceOrdersAgainstContinuousSimulation) {
  // Global error of n_sub sub-steps over one interval vs the extrapolation simulator at
  // rtol 1e-12: halving h divides it by 2 (euler), 4 (trapezoid), 16 (rk4, gauss2), 32 (radau3).
  ArmModel model(two_link_params());
  const int n = model.n_links();
  const Vec X = test_state(model, 44), Ta = Vec::LinSpaced(n, 0.3, -0.2), Tb = Vec::LinSpaced(n, -0.1, 0.4);
  const double wmax = max_natural_frequency(model, X.head(model.n_coordinates()), kPl);
  const double Om = 2.0 / wmax;
  SimulationOptions opt;
  opt.rtol = 1e-12;
  opt.atol = 1e-14;
  Vec t(2);
  t << 0, Om;
  Mat held(n, 1), lin(n, 2);
  held.col(0) = Ta;
  lin << Ta, Tb;
  const Vec ref_held = simulate(model, X, t, held, false, kPl, opt).X.col(1);
  const Vec ref_lin = simulate(model, X, t, lin, true, kPl, opt).X.col(1);
  struct Case {
    Scheme s;
    double order;
    int n0;
    TorqueShape torque;
  };
  // Linear torque: rk4's stages read the torque at their own times, so it keeps its order.
  for (Case c : {Case{Scheme::Euler, 1, 64, TorqueShape::Held}, Case{Scheme::Trapezoid, 2, 8, TorqueShape::Held},
                 Case{Scheme::RK4, 4, 16, TorqueShape::Held}, Case{Scheme::Euler, 1, 64, TorqueShape::Linear},
                 Case{Scheme::RK4, 4, 16, TorqueShape::Linear}, Case{Scheme::Gauss2, 4, 4, TorqueShape::Held},
                 Case{Scheme::Gauss2, 4, 4, TorqueShape::Linear}, Case{Scheme::Radau3, 5, 4, TorqueShape::Held},
                 Case{Scheme::Radau3, 5, 4, TorqueShape::Linear}}) {
    DiscreteMap map = make_map(c.s, c.n0, Om);
    map.torque = c.torque;
    const Vec& ref = map.linear_torque() ? ref_lin : ref_held;
    std::vector<double> err;
    for (int k = 0; k < 3; ++k) {
      map.n_sub = c.n0 << k;
      const Vec Xn = step(model, map, X, Ta, Tb, kPl);
      err.push_back((Xn - ref).lpNorm<Eigen::Infinity>());
    }
    for (int k = 0; k + 1 < 3; ++k) {
      const double ratio = err[k] / err[k + 1], expect = std::pow(2.0, c.order);
      EXPECT_NEAR(std::log2(ratio), c.order, 0.15) << name(c.s) << (map.linear_torque() ? " linear" : " held")
                                                   << ": errors " << err[0] << ", " << err[1] << ", "
                                                   << err[2] << " ratio " << ratio << " (expected " << expect << ")";
    }
  }
}

// ---------------------------------------------------------------------------------------
// The collocation schemes (gauss2, radau3).

TEST(Collocation, TableauxSatisfyTheirOrderAndCollocationConditions) {
  // Gauss s = 2: B(4) and C(2); Radau IIA s = 3: B(5), C(3), c_3 = 1 and b = last row of A.
  for (auto [s, order] : {std::pair{Scheme::Gauss2, 4}, std::pair{Scheme::Radau3, 5}}) {
    SCOPED_TRACE(name(s));
    const ButcherTableau& t = butcher_tableau(s);
    const int st = t.stages();
    EXPECT_EQ(st, s == Scheme::Gauss2 ? 2 : 3);
    for (int k = 1; k <= order; ++k)
      EXPECT_NEAR(t.b.dot(t.c.array().pow(k - 1).matrix()), 1.0 / k, 1e-15) << "B(" << k << ")";
    // order exactly: B(order + 1) fails
    EXPECT_GT(std::abs(t.b.dot(t.c.array().pow(order).matrix()) - 1.0 / (order + 1)), 1e-6);
    for (int k = 1; k <= st; ++k)
      EXPECT_TRUE(vec_close(t.A * t.c.array().pow(k - 1).matrix(), t.c.array().pow(k).matrix() / k, 1e-15))
          << "C(" << k << ")";
  }
  const ButcherTableau& r = butcher_tableau(Scheme::Radau3);
  EXPECT_EQ(r.c[2], 1.0);
  EXPECT_TRUE(vec_close(r.b, r.A.row(2).transpose(), 0.0));
}

// The map is the tableau's step: stages solved here by plain fixed-point iteration (h w_max
// = 0.3, a contraction), torque linear and read at the stage times c_i.
TEST(Collocation, MapIsTheTableauStepWithStageTorques) {
  ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state();
  const Vec X = test_state(model, 45), Ta = Vec::LinSpaced(n, 0.5, -0.4), Tb = Vec::LinSpaced(n, -0.3, 0.6);
  const double Om = omega_for(model, X, 0.6);
  for (Scheme s : {Scheme::Gauss2, Scheme::Radau3}) {
    SCOPED_TRACE(name(s));
    const ButcherTableau& t = butcher_tableau(s);
    const int st = t.stages();
    auto tableau_step = [&](const Vec& Y, double h, double la, double lb, bool linear) {
      std::vector<Vec> K(st, Vec::Zero(ns));
      for (int it = 0; it < 200; ++it) {
        std::vector<Vec> Kn(st);
        for (int i = 0; i < st; ++i) {
          Vec Yi = Y;
          for (int j = 0; j < st; ++j) Yi += h * t.A(i, j) * K[j];
          const double lam = la + t.c[i] * (lb - la);
          Kn[i] = f_of(model, Yi, linear ? Vec((1 - lam) * Ta + lam * Tb) : Ta, kPl);
        }
        K = Kn;
      }
      Vec Yn = Y;
      for (int i = 0; i < st; ++i) Yn += h * t.b[i] * K[i];
      return Yn;
    };
    for (TorqueShape shape : {TorqueShape::Held, TorqueShape::Linear}) {
      const bool linear = shape == TorqueShape::Linear;
      DiscreteMap map = make_map(s, 1, Om / 2);
      map.torque = shape;
      EXPECT_TRUE(vec_close(step(model, map, X, Ta, Tb, kPl), tableau_step(X, Om / 2, 0, 1, linear), 1e-12));
      map = make_map(s, 2, Om);
      map.torque = shape;
      const Vec two = tableau_step(tableau_step(X, Om / 2, 0, 0.5, linear), Om / 2, 0.5, 1, linear);
      EXPECT_TRUE(vec_close(step(model, map, X, Ta, Tb, kPl), two, 1e-12)) << (linear ? "linear" : "held");
    }
  }
}

// Px, Pp and the interior sub-steps' Jacobians sub_Jx, sub_Jp against central differences,
// on a two-link arm with two modes per link at h w_max = 4 per sub-step (past rk4's
// stability limit 2.8: the implicit schemes' own regime).
TEST(Collocation, JacobiansAndSubStepJacobiansMatchCentralDifferences) {
  ArmModel model(two_link_two_mode_params());
  const int n = model.n_links(), ns = model.n_state(), n1 = model.n_coordinates(), w = n1 + n;
  ASSERT_EQ(n1, 6);
  const Vec X = test_state(model, 46);
  const Vec Ta = Vec::LinSpaced(n, 0.4, -0.3), Tb = Vec::LinSpaced(n, -0.2, 0.5);
  const int n_sub = 3;
  for (Scheme s : {Scheme::Gauss2, Scheme::Radau3}) {
    for (TorqueShape shape : {TorqueShape::Held, TorqueShape::Linear}) {
      SCOPED_TRACE(name(s) + (shape == TorqueShape::Linear ? " linear" : " held"));
      DiscreteMap map = make_map(s, n_sub, n_sub * omega_for(model, X, 4.0));
      map.torque = shape;
      const bool lin = map.linear_torque();
      const int np = map.torque_params(n) + 2;
      IntervalJacobian J;
      const Vec Xn = step(model, map, X, Ta, Tb, kPl, &J);
      ASSERT_EQ(J.sub_x.rows(), w);
      ASSERT_EQ(J.sub_x.cols(), n_sub - 1);
      ASSERT_EQ(J.sub_Jx.rows(), w * (n_sub - 1));
      ASSERT_EQ(J.sub_Jx.cols(), ns);
      ASSERT_EQ(J.sub_Jp.cols(), np);
      // values_only: the same sub-step values, the derivatives left alone.
      IntervalJacobian V;
      V.values_only = true;
      EXPECT_TRUE(vec_close(step(model, map, X, Ta, Tb, kPl, &V), Xn, 0.0));
      EXPECT_TRUE(columns_close(V.sub_x, J.sub_x, 0.0, 1e-14));
      EXPECT_EQ(V.Px.size() + V.Pp.size() + V.sub_Jx.size() + V.sub_Jp.size(), 0);

      // [X(j+1); z, thetadot at sub-steps 1 .. n_sub-1] as one vector.
      auto all = [&](const Vec& Y, const Vec& ta, const Vec& tb, const Payload& pl) {
        IntervalJacobian Jv;
        Jv.values_only = true;
        Vec out(ns + w * (n_sub - 1));
        out.head(ns) = step(model, map, Y, ta, tb, pl, &Jv);
        out.tail(w * (n_sub - 1)) = Eigen::Map<const Vec>(Jv.sub_x.data(), w * (n_sub - 1));
        return out;
      };
      Vec sx = Vec::Constant(ns, 1e-4);
      sx.segment(n, n1 - n).setConstant(1e-5);
      const Mat Dx = fd_jacobian([&](const Vec& Y) { return all(Y, Ta, Tb, kPl); }, X, sx);
      EXPECT_TRUE(columns_close(J.Px, Dx.topRows(ns), 1e-7));
      EXPECT_TRUE(columns_close(J.sub_Jx, Dx.bottomRows(w * (n_sub - 1)), 1e-7));
      Vec p(np);
      p.head(n) = Ta;
      if (lin) p.segment(n, n) = Tb;
      p[np - 2] = kPl.mass;
      p[np - 1] = kPl.inertia;
      Vec sp = Vec::Constant(np, 1e-3);
      sp[np - 1] = 2e-5;
      const Mat Dp = fd_jacobian(
          [&](const Vec& q) {
            return all(X, q.head(n), lin ? Vec(q.segment(n, n)) : Tb, Payload{q[np - 2], q[np - 1]});
          },
          p, sp);
      EXPECT_TRUE(columns_close(J.Pp, Dp.topRows(ns), 1e-7));
      EXPECT_TRUE(columns_close(J.sub_Jp, Dp.bottomRows(w * (n_sub - 1)), 1e-7));
      // The Jacobians are not trivially near the identity at this step.
      EXPECT_GT((J.Px - Mat::Identity(ns, ns)).lpNorm<Eigen::Infinity>(), 0.1);
    }
  }
}

TEST(Collocation, NewtonThatCannotConvergeThrows) {
  ArmModel model(two_link_two_mode_params());
  const int n = model.n_links();
  const Vec X = test_state(model, 47), T = Vec::LinSpaced(n, 0.4, -0.3);
  for (Scheme s : {Scheme::Gauss2, Scheme::Radau3}) {
    DiscreteMap map = make_map(s, 1, omega_for(model, X, 3.0));
    EXPECT_NO_THROW(step(model, map, X, T, T, kPl)) << name(s);
    map.newton_max_iter = 1;
    try {
      step(model, map, X, T, T, kPl);
      ADD_FAILURE() << name(s) << ": no exception with one Newton iteration";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(name(s) + ": Newton"), std::string::npos) << e.what();
    }
  }
}

// ---------------------------------------------------------------------------------------

// Discrete inverse dynamics: the joint angles of a rollout under known torques are tracked
// back to those torques (unique: the joint angles are collocated with the torques), from a
// guess far off, for every scheme; the tracked rollout passes through the path.
TEST(TrackJointPath, RecoversTheTorquesOfARollout) {
  ArmModel model(three_link_params());
  const int n = model.n_links(), m = 5;
  const Vec X1 = test_state(model, 52);
  for (Scheme s : {Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3}) {
    const DiscreteMap map = make_map(s, 3, 0.004);
    const int cols = torque_is_linear(s) ? m + 1 : m;
    Mat T(n, cols);
    for (int j = 0; j < cols; ++j) T.col(j) = Vec::LinSpaced(n, 0.3 * std::sin(j), -0.2 * j + 0.1);
    const Mat Xs = rollout(model, map, X1, T, kPl, m);
    const Mat q_path = Xs.topRows(n);
    Mat guess = Mat::Zero(n, cols);
    if (torque_is_linear(s)) guess.col(0) = T.col(0);  // linear torque: T(0) is kept
    const PathTracking tr = track_joint_path(model, map, X1, q_path, guess, kPl);
    EXPECT_EQ(tr.failed_interval, -1) << name(s);
    EXPECT_LT(tr.max_residual, 1e-11) << name(s);
    EXPECT_LT((tr.T - T).cwiseAbs().maxCoeff(), 1e-7) << name(s);
    EXPECT_LT((tr.Xs.topRows(n) - q_path).cwiseAbs().maxCoeff(), 1e-11) << name(s);
    const Mat Xr = rollout(model, map, X1, tr.T, kPl, m);
    EXPECT_LT((Xr - tr.Xs).cwiseAbs().maxCoeff(), 1e-14) << name(s);
    EXPECT_THROW(track_joint_path(model, map, X1, q_path.topRows(n - 1), guess, kPl), std::invalid_argument);
  }
}

TEST(Rollout, EqualsRepeatedIntervalMap) {
  ArmModel model(three_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 6;
  const Vec X1 = test_state(model, 51);
  for (Scheme s : {Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3}) {
    const DiscreteMap map = make_map(s, 2, 0.004);
    const int cols = torque_is_linear(s) ? m + 1 : m;
    Mat T(n, cols);
    for (int j = 0; j < cols; ++j) T.col(j) = Vec::LinSpaced(n, 0.1 * j, -0.05 * j + 0.2);
    const Mat Xs = rollout(model, map, X1, T, kPl, m);
    ASSERT_EQ(Xs.rows(), ns);
    ASSERT_EQ(Xs.cols(), m + 1);
    EXPECT_EQ(Vec(Xs.col(0)), X1);
    Vec X = X1;
    for (int j = 0; j < m; ++j) {
      X = step(model, map, X, T.col(j), torque_is_linear(s) ? Vec(T.col(j + 1)) : Vec(T.col(j)), kPl);
      EXPECT_TRUE(vec_close(Xs.col(j + 1), X, 1e-14)) << name(s) << " interval " << j;
    }
    // Shapes: held torques n x m, linear n x (m+1); m >= 1; finite X1.
    EXPECT_THROW(rollout(model, map, X1, Mat::Zero(n, cols + 1), kPl, m), std::invalid_argument);
    EXPECT_THROW(rollout(model, map, X1, Mat::Zero(n + 1, cols), kPl, m), std::invalid_argument);
    EXPECT_THROW(rollout(model, map, X1, T, kPl, 0), std::invalid_argument);
    EXPECT_THROW(rollout(model, map, Vec::Zero(ns - 1), T, kPl, m), std::invalid_argument);
    Vec Xnan = X1;
    Xnan[2] = kNaN;
    EXPECT_THROW(rollout(model, map, Xnan, T, kPl, m), std::invalid_argument);
    Mat Tnan = T;
    Tnan(0, cols - 1) = kNaN;
    EXPECT_THROW(rollout(model, map, X1, Tnan, kPl, m), std::invalid_argument);
    EXPECT_THROW(rollout(model, map, X1, T, Payload{-1.0, 0.0}, m), std::invalid_argument);
  }
}

TEST(Linearise, BlocksEqualIntervalMapJacobiansAnyThreads) {
  ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 10;
  const Vec X1 = test_state(model, 61);
  std::mt19937 rng(62);
  for (Scheme s : {Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3}) {
    const DiscreteMap map = make_map(s, 2, 0.005);
    const int cols = torque_is_linear(s) ? m + 1 : m;
    const Mat T = Mat::NullaryExpr(n, cols, [&]() { return std::uniform_real_distribution<double>(-0.5, 0.5)(rng); });
    // An iterate that is not a trajectory of the map (as after an LP step).
    Mat Xs = rollout(model, map, X1, T, kPl, m);
    for (int j = 1; j <= m; ++j) Xs.col(j) += 1e-3 * random_vec(ns, rng, 1.0);
    const Linearisation L1 = linearise(model, map, Xs, T, kPl, 1);
    ASSERT_EQ(L1.m, m);
    ASSERT_EQ(L1.n, n);
    ASSERT_EQ(L1.n1, model.n_coordinates());
    ASSERT_EQ(L1.np(), map.torque_params(n) + 2);
    ASSERT_EQ(L1.Psi_x.rows(), ns);
    ASSERT_EQ(L1.Psi_x.cols(), ns * m);
    ASSERT_EQ(L1.Psi_p.cols(), L1.np() * m);
    ASSERT_EQ(L1.F.cols(), m);
    EXPECT_EQ(L1.Xs, Xs);
    EXPECT_EQ(L1.T, T);
    EXPECT_EQ(L1.payload.mass, kPl.mass);
    EXPECT_EQ(L1.payload.inertia, kPl.inertia);
    for (int j = 0; j < m; ++j) {
      IntervalJacobian J;
      const Vec Fj = step(model, map, Xs.col(j), T.col(j), torque_is_linear(s) ? Vec(T.col(j + 1)) : Vec(T.col(j)), kPl, &J);
      SCOPED_TRACE(std::string(name(s)) + " interval " + std::to_string(j));
      EXPECT_TRUE(vec_close(L1.F.col(j), Fj, 1e-14));
      EXPECT_TRUE(columns_close(L1.psi_x(j), J.Px, 1e-14, 1e-3));
      EXPECT_TRUE(columns_close(L1.psi_p(j), J.Pp, 1e-14, 1e-3));
    }
    // Threads: identical results, whatever the split (0 = hardware concurrency).
    for (int threads : {2, 3, 0}) {
      const Linearisation Lt = linearise(model, map, Xs, T, kPl, threads);
      EXPECT_EQ(Lt.Psi_x, L1.Psi_x) << "threads = " << threads;
      EXPECT_EQ(Lt.Psi_p, L1.Psi_p) << "threads = " << threads;
      EXPECT_EQ(Lt.F, L1.F) << "threads = " << threads;
    }
  }
}

TEST(RolloutValues, HoldsTheLinearisationValuesOfTheRolloutWithoutJacobians) {
  ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 5;
  const Vec X1 = test_state(model, 71);
  for (Scheme s : {Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3}) {
    SCOPED_TRACE(name(s));
    const DiscreteMap map = make_map(s, 3, 0.005);
    const int cols = torque_is_linear(s) ? m + 1 : m;
    Mat T(n, cols);
    for (int j = 0; j < cols; ++j) T.col(j) = Vec::LinSpaced(n, 0.2 * j - 0.3, 0.1 - 0.05 * j);
    const Mat Xs = rollout(model, map, X1, T, kPl, m);
    const Linearisation L = linearise(model, map, Xs, T, kPl, 1);
    const Linearisation V = rollout_values(model, map, X1, T, kPl, m);
    EXPECT_FALSE(V.has_jacobians);
    EXPECT_TRUE(L.has_jacobians);
    EXPECT_EQ(V.m, m);
    EXPECT_EQ(V.T, T);
    EXPECT_TRUE(columns_close(V.Xs, Xs, 1e-14, 1e-14));
    EXPECT_TRUE(columns_close(V.F, L.F, 1e-14, 1e-14));
    ASSERT_EQ(V.sub_x.rows(), L.sub_x.rows());
    EXPECT_TRUE(columns_close(V.sub_x, L.sub_x, 1e-14, 1e-14));
    // every derivative zero, in the shapes assemble_lp reads
    EXPECT_EQ(V.Psi_x.rows(), ns);
    EXPECT_EQ(V.Psi_x.cols(), ns * m);
    EXPECT_EQ(V.Psi_p.cols(), V.np() * m);
    EXPECT_EQ(V.sub_Jx.rows(), L.sub_Jx.rows());
    EXPECT_EQ(V.sub_Jp.cols(), L.sub_Jp.cols());
    EXPECT_EQ(V.Psi_x.norm() + V.Psi_p.norm() + V.sub_Jx.norm() + V.sub_Jp.norm(), 0.0);
    EXPECT_THROW(rollout_values(model, map, X1, T, kPl, 0), std::invalid_argument);
  }
}

TEST(Linearise, RejectsBadInputsAndPropagatesWorkerErrors) {
  ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state(), m = 10;
  const DiscreteMap map = make_map(Scheme::RK4, 1, 0.005);
  const Mat Xs = Mat::Zero(ns, m + 1), T = Mat::Zero(n, m);
  EXPECT_NO_THROW(linearise(model, map, Xs, T, kPl, 2));
  EXPECT_THROW(linearise(model, map, Mat::Zero(ns + 1, m + 1), T, kPl), std::invalid_argument);
  EXPECT_THROW(linearise(model, map, Mat::Zero(ns, 1), Mat::Zero(n, 0), kPl), std::invalid_argument);
  EXPECT_THROW(linearise(model, map, Xs, Mat::Zero(n, m + 1), kPl), std::invalid_argument);
  EXPECT_THROW(linearise(model, make_map(Scheme::Trapezoid, 1, 0.005), Xs, T, kPl), std::invalid_argument);
  EXPECT_THROW(linearise(model, map, Xs, Mat::Zero(n + 1, m), kPl), std::invalid_argument);
  Mat Xnan = Xs, Tnan = T;
  Xnan(3, 4) = kNaN;
  Tnan(1, 7) = -INFINITY;
  EXPECT_THROW(linearise(model, map, Xnan, T, kPl, 2), std::invalid_argument);
  EXPECT_THROW(linearise(model, map, Xs, Tnan, kPl, 2), std::invalid_argument);
  EXPECT_THROW(linearise(model, make_map(Scheme::RK4, 0, 0.005), Xs, T, kPl), std::invalid_argument);
  EXPECT_THROW(linearise(model, map, Xs, T, Payload{kNaN, 0}, 2), std::invalid_argument);
  // An error inside a worker thread (Newton cannot converge in one iteration) reaches the caller.
  DiscreteMap bad = make_map(Scheme::Trapezoid, 1, 0.01);
  bad.newton_max_iter = 1;
  Mat Xm = Xs;
  Xm.row(0).setConstant(0.3);
  Xm.row(n + model.n_coordinates()).setConstant(2.0);
  EXPECT_THROW(linearise(model, bad, Xm, Mat::Zero(n, m + 1), kPl, 2), std::runtime_error);
}

TEST(IntervalMap, RejectsBadInputs) {
  ArmModel model(two_link_params());
  const int n = model.n_links(), ns = model.n_state();
  DynamicsData data(model);
  const Vec X = Vec::Zero(ns), T = Vec::Zero(n);
  Vec out(ns), outbad(ns + 1);
  for (Scheme s : {Scheme::Euler, Scheme::RK4, Scheme::Trapezoid, Scheme::Gauss2, Scheme::Radau3}) {
    SCOPED_TRACE(name(s));
    const DiscreteMap map = make_map(s, 1, 0.01);
    EXPECT_NO_THROW(interval_map(model, data, map, X, T, T, kPl, out, nullptr));
    EXPECT_THROW(interval_map(model, data, map, Vec::Zero(ns - 1), T, T, kPl, out, nullptr), std::invalid_argument);
    EXPECT_THROW(interval_map(model, data, map, X, Vec::Zero(n + 1), T, kPl, out, nullptr), std::invalid_argument);
    EXPECT_THROW(interval_map(model, data, map, X, T, T, kPl, outbad, nullptr), std::invalid_argument);
    Vec Xnan = X, Tnan = T;
    Xnan[ns - 1] = kNaN;
    Tnan[0] = kNaN;
    IntervalJacobian J;
    EXPECT_THROW(interval_map(model, data, map, Xnan, T, T, kPl, out, &J), std::invalid_argument);
    EXPECT_THROW(interval_map(model, data, map, X, Tnan, T, kPl, out, &J), std::invalid_argument);
    EXPECT_THROW(interval_map(model, data, map, X, T, T, Payload{0, -1}, out, &J), std::invalid_argument);
    if (torque_is_linear(s)) {
      EXPECT_THROW(interval_map(model, data, map, X, T, Vec::Zero(n - 1), kPl, out, nullptr), std::invalid_argument);
      EXPECT_THROW(interval_map(model, data, map, X, T, Tnan, kPl, out, nullptr), std::invalid_argument);
    }
    for (int ns_bad : {0, -2}) EXPECT_THROW(interval_map(model, data, make_map(s, ns_bad, 0.01), X, T, T, kPl, out, nullptr), std::invalid_argument);
    for (double Om : {0.0, -0.01, kNaN, double(INFINITY)})
      EXPECT_THROW(interval_map(model, data, make_map(s, 1, Om), X, T, T, kPl, out, nullptr), std::invalid_argument);
  }
}

// ---------------------------------------------------------------------------------------
// Continuous simulation (docs/method.md §1.5 check (b), §5.7).

TEST(Simulate, ConservesEnergyInFreeSwing) {
  // tau = 0, no damping: T + V constant to 1e-8 relative over 10 s, without and with gravity.
  for (bool gravity : {false, true}) {
    ArmParams p = two_link_params(gravity, /*damping=*/false);
    ArmModel model(p);
    const int n = model.n_links(), n1 = model.n_coordinates();
    Vec X0 = Vec::Zero(model.n_state());
    X0[0] = 0.3;
    X0[1] = 1.2;
    X0[n] = 0.01;            // deflection of link 1 mode 1
    X0[n1 + 0] = 1.5;        // joint rates
    X0[n1 + 1] = -2.0;
    const int K = 20;
    const Vec t = Vec::LinSpaced(K + 1, 0.0, 10.0);
    SimulationOptions opt;
    opt.rtol = 1e-11;
    opt.atol = 1e-13;
    const SimulationResult r = simulate(model, X0, t, Mat::Zero(n, K), false, Payload{}, opt);
    ASSERT_EQ(r.X.cols(), K + 1);
    ASSERT_EQ(r.t.size(), K + 1);
    EXPECT_EQ(r.t[K], 10.0);
    const double E0 = energy(model, X0, Payload{});
    // Scale: the kinetic energy of the swing (E itself may be ~0 with gravity's datum).
    const double scale = std::max(std::abs(E0), kinetic_energy(model, X0, Payload{}));
    double worst = 0;
    for (int k = 0; k <= K; ++k) worst = std::max(worst, std::abs(energy(model, r.X.col(k), Payload{}) - E0) / scale);
    EXPECT_LT(worst, 1e-8) << (gravity ? "gravity" : "no gravity");
    // It actually swung.
    EXPECT_GT((r.X.col(K) - X0).lpNorm<Eigen::Infinity>(), 0.1);
    EXPECT_GT(r.steps, 0);
  }
}

TEST(Simulate, DampingDissipatesAndTorqueDoesWork) {
  ArmModel model(two_link_params(/*gravity=*/false, /*damping=*/true));
  const int n = model.n_links(), n1 = model.n_coordinates();
  Vec X0 = Vec::Zero(model.n_state());
  X0[n] = 0.02;
  X0[n + 2] = -0.01;
  X0[n1] = 1.0;
  const int K = 10;
  const Vec t = Vec::LinSpaced(K + 1, 0.0, 2.0);
  SimulationOptions opt;
  const SimulationResult r = simulate(model, X0, t, Mat::Zero(n, K), false, Payload{}, opt);
  double prev = energy(model, X0, Payload{});
  for (int k = 1; k <= K; ++k) {
    const double E = energy(model, r.X.col(k), Payload{});
    EXPECT_LT(E, prev) << "step " << k;
    prev = E;
  }
  // Without damping, torque on a rigid link from rest: work = energy (tau theta at the end).
  ArmParams p;
  p.links.push_back(link(0.6, 1.0, 30.0, 0, 0.0, 0.01));
  ArmModel rigid(p);
  Vec t2(2);
  t2 << 0, 0.5;
  Mat tau(1, 1);
  tau << 0.7;
  const SimulationResult r2 = simulate(rigid, Vec::Zero(2), t2, tau, false, Payload{}, opt);
  const double J = 1.0 * 0.6 * 0.36 / 3 + 0.01;
  EXPECT_NEAR(r2.X(0, 1), 0.5 * 0.7 / J * 0.25, 1e-9);
  EXPECT_NEAR(r2.X(1, 1), 0.7 / J * 0.5, 1e-9);
}

TEST(Simulate, LinearTorqueMatchesClosedFormAndRejectsBadInputs) {
  // Rigid link, no gravity, torque ramp tau(t) = a + (b - a) t / T: theta = (a t^2/2 + (b-a) t^3 / (6T)) / J.
  ArmParams p;
  p.links.push_back(link(0.5, 2.0, 30.0, 0, 0.0, 0.02));
  ArmModel model(p);
  const double J = 2.0 * 0.5 * 0.25 / 3 + 0.02, a = 0.4, b = -0.6, Tf = 0.8;
  Vec t(3);
  t << 0, Tf / 2, Tf;
  Mat tau(1, 3);
  tau << a, 0.5 * (a + b), b;
  SimulationOptions opt;
  opt.samples_per_interval = 4;
  const SimulationResult r = simulate(model, Vec::Zero(2), t, tau, true, Payload{}, opt);
  ASSERT_EQ(r.t.size(), 9);
  for (int k = 0; k < r.t.size(); ++k) {
    const double tk = r.t[k];
    EXPECT_NEAR(r.X(0, k), (a * tk * tk / 2 + (b - a) * tk * tk * tk / (6 * Tf)) / J, 1e-10);
    EXPECT_NEAR(r.X(1, k), (a * tk + (b - a) * tk * tk / (2 * Tf)) / J, 1e-10);
  }
  const Vec X0 = Vec::Zero(2);
  Vec Xnan = X0;
  Xnan[1] = kNaN;
  EXPECT_THROW(simulate(model, Vec::Zero(3), t, tau, true, Payload{}, opt), std::invalid_argument);
  EXPECT_THROW(simulate(model, Xnan, t, tau, true, Payload{}, opt), std::invalid_argument);
  EXPECT_THROW(simulate(model, X0, t, tau, false, Payload{}, opt), std::invalid_argument);  // needs 1 x 2
  EXPECT_THROW(simulate(model, X0, t, Mat::Zero(2, 3), true, Payload{}, opt), std::invalid_argument);
  Vec tbad = t;
  tbad[2] = tbad[1];
  EXPECT_THROW(simulate(model, X0, tbad, tau, true, Payload{}, opt), std::invalid_argument);
  tbad[2] = kNaN;
  EXPECT_THROW(simulate(model, X0, tbad, tau, true, Payload{}, opt), std::invalid_argument);
  EXPECT_THROW(simulate(model, X0, Vec::Zero(1), Mat::Zero(1, 1), true, Payload{}, opt), std::invalid_argument);
  Mat taunan = tau;
  taunan(0, 1) = kNaN;
  EXPECT_THROW(simulate(model, X0, t, taunan, true, Payload{}, opt), std::invalid_argument);
  EXPECT_THROW(simulate(model, X0, t, tau, true, Payload{-1, 0}, opt), std::invalid_argument);
  SimulationOptions bad = opt;
  bad.rtol = 0;
  EXPECT_THROW(simulate(model, X0, t, tau, true, Payload{}, bad), std::invalid_argument);
  bad = opt;
  bad.atol = kNaN;
  EXPECT_THROW(simulate(model, X0, t, tau, true, Payload{}, bad), std::invalid_argument);
  bad = opt;
  bad.extrapolation_stages = 1;
  EXPECT_THROW(simulate(model, X0, t, tau, true, Payload{}, bad), std::invalid_argument);
  bad = opt;
  bad.samples_per_interval = 0;
  EXPECT_THROW(simulate(model, X0, t, tau, true, Payload{}, bad), std::invalid_argument);
}

TEST(Simulate, InterruptedCallbackStopsTheRun) {
  ArmModel model(two_link_params(/*gravity=*/false, /*damping=*/false));
  const int n = model.n_links();
  Vec X0 = Vec::Zero(model.n_state());
  X0[n] = 0.01;
  const Vec t = Vec::LinSpaced(2, 0.0, 1000.0);
  SimulationOptions opt;
  long polls = 0;
  opt.interrupted = [&polls] { return ++polls == 3; };
  EXPECT_THROW(simulate(model, X0, t, Mat::Zero(n, 1), false, Payload{}, opt), SimulationInterrupted);
  EXPECT_EQ(polls, 3);  // polled every kPollSteps steps, stopped at the first true
  // never interrupted: the run completes and polls in proportion to its steps
  polls = 0;
  opt.interrupted = [&polls] { ++polls; return false; };
  const SimulationResult r = simulate(model, X0, Vec::LinSpaced(2, 0.0, 1.0), Mat::Zero(n, 1), false, Payload{}, opt);
  EXPECT_EQ(polls, 1 + (r.steps + r.rejected - 1) / SimulationOptions::kPollSteps);
}
