// Dynamics tests (docs/method.md §1): mass matrix, inverse dynamics, state derivative and its Jacobians,
// energies, kinematics, tip deviation, input validation. The reference energies are computed
// here from the definitions of docs/method.md §1 (positions of mass elements by quadrature, velocities by
// finite differences along z'), independently of the modal integrals used by the library.
#include <Eigen/Eigenvalues>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "test_util.hpp"

using namespace flexdlcc;
using namespace flexdlcc_test;

namespace {

// ---------------------------------------------------------------------------------------
// Independent reference from the kinematics and energies of docs/method.md §1.2-1.3.

constexpr int kPanels = 24, kNodes = 5, kQ = kPanels * kNodes;
const double kXg[5] = {-0.9061798459386640, -0.5384693101056831, 0.0, 0.5384693101056831, 0.9061798459386640};
const double kWg[5] = {0.2369268850561891, 0.4786286704993665, 0.5688888888888889, 0.4786286704993665,
                       0.2369268850561891};

// Quadrature node q on [0, L] and its weight.
double node(double L, int q) {
  const int p = q / kNodes, j = q % kNodes;
  const double lo = L * p / kPanels, hi = L * (p + 1) / kPanels;
  return 0.5 * (lo + hi) + 0.5 * (hi - lo) * kXg[j];
}
double weight(double L, int q) { return 0.5 * (L / kPanels) * kWg[q % kNodes]; }

Vec2 rotate(double A, double x, double y) { return Vec2(std::cos(A) * x - std::sin(A) * y, std::sin(A) * x + std::cos(A) * y); }

double deflection(const LinkModel& lm, const Vec& z, double x, int d) {
  double w = 0;
  for (int k = 0; k < lm.p.modes; ++k) {
    const ModeShape& s = lm.shapes[k];
    w += z[lm.first_mode + k] * (d == 0 ? s.value(x) : d == 1 ? s.slope(x) : s.curvature(x));
  }
  return w;
}

// Layout of ref_config: [r_i(x_q): 2 n kQ] [p_1..p_{n+1}: 2 (n+1)] [A_1..A_n, A_tip: n+1].
Vec ref_config(const ArmModel& m, const Vec& z) {
  const int n = m.n_links();
  Vec out(2 * n * kQ + 2 * (n + 1) + (n + 1));
  const int jp = 2 * n * kQ, ja = jp + 2 * (n + 1);
  Vec2 p = Vec2::Zero();
  double A = 0;
  for (int i = 0; i < n; ++i) {
    const LinkModel& lm = m.link(i);
    const double L = lm.p.length;
    A += z[i];
    out.segment<2>(jp + 2 * i) = p;
    out[ja + i] = A;
    for (int q = 0; q < kQ; ++q) {
      const double x = node(L, q);
      out.segment<2>(2 * (i * kQ + q)) = p + rotate(A, x, deflection(lm, z, x, 0));
    }
    p += rotate(A, L, deflection(lm, z, L, 0));
    A += deflection(lm, z, L, 1);
  }
  out.segment<2>(jp + 2 * n) = p;
  out[ja + n] = A;
  return out;
}

double ref_kinetic(const ArmModel& m, const Vec& z, const Vec& zd, const Payload& pl) {
  const int n = m.n_links(), jp = 2 * n * kQ, ja = jp + 2 * (n + 1);
  auto cfg = [&](const Vec& zz) { return ref_config(m, zz); };
  const Vec v = fd_dir(cfg, z, zd, 1e-3);
  double T = 0;
  for (int i = 0; i < n; ++i) {
    const LinkModel& lm = m.link(i);
    for (int q = 0; q < kQ; ++q)
      T += 0.5 * lm.p.mass_per_length * weight(lm.p.length, q) * v.segment<2>(2 * (i * kQ + q)).squaredNorm();
    T += 0.5 * lm.p.hub_mass * v.segment<2>(jp + 2 * i).squaredNorm();  // hub 1 is at the fixed base
    T += 0.5 * lm.p.hub_inertia * v[ja + i] * v[ja + i];
  }
  T += 0.5 * (m.tip_mass() + pl.mass) * v.segment<2>(jp + 2 * n).squaredNorm();
  T += 0.5 * (m.tip_inertia() + pl.inertia) * v[ja + n] * v[ja + n];
  return T;
}

double ref_potential(const ArmModel& m, const Vec& z, const Payload& pl) {
  const int n = m.n_links(), jp = 2 * n * kQ;
  const Vec c = ref_config(m, z);
  const Vec2 g = m.gravity();
  double V = 0;
  for (int i = 0; i < n; ++i) {
    const LinkModel& lm = m.link(i);
    const double L = lm.p.length;
    for (int q = 0; q < kQ; ++q) {
      const double x = node(L, q), w = weight(L, q), kappa = deflection(lm, z, x, 2);
      V += 0.5 * lm.p.EI * w * kappa * kappa;
      V -= lm.p.mass_per_length * w * g.dot(c.segment<2>(2 * (i * kQ + q)));
    }
    V -= lm.p.hub_mass * g.dot(c.segment<2>(jp + 2 * i));
  }
  V -= (m.tip_mass() + pl.mass) * g.dot(c.segment<2>(jp + 2 * n));
  return V;
}

Mat M_of(const ArmModel& m, const Vec& z, const Payload& pl) {
  Mat M(m.n_coordinates(), m.n_coordinates());
  mass_matrix(m, z, pl, M);
  return M;
}

Vec ID(const ArmModel& m, const Vec& z, const Vec& zd, const Vec& zdd, const Payload& pl) {
  Vec Q(m.n_coordinates());
  inverse_dynamics(m, z, zd, zdd, pl, Q);
  return Q;
}

Vec f_of(const ArmModel& m, const Vec& X, const Vec& tau, const Payload& pl) {
  DynamicsData d(m);
  Vec Xd(m.n_state());
  state_derivative(m, d, X, tau, pl, Xd);
  return Xd;
}

// Diagonal modal damping matrix of docs/method.md §1.3: 2 z_i w_ik M_kk on delta_ik.
Mat damping_matrix(const ArmModel& m) {
  Mat D = Mat::Zero(m.n_coordinates(), m.n_coordinates());
  for (const LinkModel& lm : m.links())
    for (int k = 0; k < lm.p.modes; ++k)
      D(lm.first_mode + k, lm.first_mode + k) = 2 * lm.p.damping_ratio * lm.omega[k] * lm.p.mass_per_length * lm.p.length / 4;
  return D;
}

struct NamedArm {
  const char* name;
  ArmParams params;
  double defl;  // deflection scale of random states [m]
};

std::vector<NamedArm> arms() {
  return {{"two_link", two_link_params(), 0.03},
          {"three_link", three_link_params(), 0.02},
          {"paper", paper_params(), 0.05}};
}

const Payload kPayload{0.35, 0.004};

}  // namespace

// ---------------------------------------------------------------------------------------

TEST(MassMatrix, SymmetricPositiveDefiniteAtRandomStates) {
  std::mt19937 rng(11);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    for (Payload pl : {Payload{}, kPayload, Payload{5.0, 0.1}}) {
      for (int t = 0; t < 20; ++t) {
        const Vec z = random_z(m, rng, a.defl * 3);
        const Mat M = M_of(m, z, pl);
        SCOPED_TRACE(std::string(a.name) + " trial " + std::to_string(t));
        ASSERT_TRUE(M.allFinite());
        EXPECT_LE((M - M.transpose()).lpNorm<Eigen::Infinity>(), 1e-14 * M.lpNorm<Eigen::Infinity>());
        Eigen::SelfAdjointEigenSolver<Mat> es(0.5 * (M + M.transpose()));
        EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);
        Eigen::LLT<Mat> llt(M);
        EXPECT_EQ(llt.info(), Eigen::Success);
      }
    }
  }
}

TEST(MassMatrix, QuadraticFormIsReferenceKineticEnergy) {
  std::mt19937 rng(12);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    for (int t = 0; t < 6; ++t) {
      const Vec z = random_z(m, rng, a.defl);
      const Mat M = M_of(m, z, kPayload);
      for (int r = 0; r < 3; ++r) {
        Vec zd = random_vec(m.n_coordinates(), rng, 1.5);
        zd.tail(m.n_modes()) *= 0.2;
        const double Tref = ref_kinetic(m, z, zd, kPayload);
        SCOPED_TRACE(std::string(a.name) + " trial " + std::to_string(t));
        EXPECT_NEAR(0.5 * zd.dot(M * zd), Tref, 1e-9 * Tref);
        Vec X(m.n_state());
        X << z, zd;
        EXPECT_NEAR(kinetic_energy(m, X, kPayload), Tref, 1e-9 * Tref);
      }
      // Every entry: polarisation with unit rates, M_jk = T(e_j + e_k) - T(e_j) - T(e_k).
      if (t == 0) {
        const int n1 = m.n_coordinates();
        Vec Td(n1);
        for (int j = 0; j < n1; ++j) Td[j] = ref_kinetic(m, z, Vec::Unit(n1, j), kPayload);
        for (int j = 0; j < n1; ++j)
          for (int k = 0; k < n1; ++k) {
            const double Mjk = j == k ? 2 * Td[j] : ref_kinetic(m, z, Vec::Unit(n1, j) + Vec::Unit(n1, k), kPayload) - Td[j] - Td[k];
            EXPECT_NEAR(M(j, k), Mjk, 1e-9 * std::sqrt(M(j, j) * M(k, k))) << a.name << " M(" << j << "," << k << ")";
          }
      }
    }
  }
}

TEST(MassMatrix, EqualsInverseDynamicsColumns) {
  std::mt19937 rng(13);
  for (const auto& a : arms()) {
    for (bool gravity : {false, true}) {
      ArmParams p = a.params;
      if (!gravity) p.gravity = Vec2::Zero();
      else p.gravity = Vec2(0.3, -9.81);
      ArmModel m(p);
      const int n1 = m.n_coordinates();
      for (int t = 0; t < 5; ++t) {
        const Vec z = random_z(m, rng, a.defl);
        const Vec zd = t == 0 ? Vec(Vec::Zero(n1)) : random_vec(n1, rng, 1.0);
        const Mat M = M_of(m, z, kPayload);
        const Vec base = ID(m, z, zd, Vec::Zero(n1), kPayload);
        Mat cols(n1, n1);
        for (int k = 0; k < n1; ++k) cols.col(k) = ID(m, z, zd, Vec::Unit(n1, k), kPayload) - base;
        SCOPED_TRACE(std::string(a.name) + (gravity ? " gravity" : " no gravity"));
        EXPECT_TRUE(columns_close(M, cols, 1e-10, 1e-3));
      }
    }
  }
}

TEST(InverseDynamics, StaticForcesAreGradientOfReferencePotential) {
  std::mt19937 rng(14);
  for (const auto& a : arms()) {
    ArmParams p = a.params;
    p.gravity = Vec2(1.1, -9.81);
    ArmModel m(p);
    const int n1 = m.n_coordinates();
    for (int t = 0; t < 5; ++t) {
      const Vec z = random_z(m, rng, a.defl);
      const double Vref = ref_potential(m, z, kPayload);
      const double scale = 9.81 * 2.0;  // |g| x (mass x length) order of magnitude
      EXPECT_NEAR(potential_energy(m, z, kPayload), Vref, 1e-11 * std::max(std::abs(Vref), scale)) << a.name;
      auto V = [&](const Vec& zz) { return Vec::Constant(1, ref_potential(m, zz, kPayload)); };
      Vec grad(n1);
      for (int j = 0; j < n1; ++j) grad[j] = fd_dir(V, z, Vec::Unit(n1, j), 1e-4)[0];
      const Vec Q = ID(m, z, Vec::Zero(n1), Vec::Zero(n1), kPayload);
      EXPECT_TRUE(vec_close(Q, grad, 1e-7)) << a.name;
    }
  }
}

TEST(InverseDynamics, VelocityTermsFollowLagrange) {
  // ID(z, z', 0) - ID(z, 0, 0) = dM/dt z' - d/dz (1/2 z'^T M z') + D z'.
  std::mt19937 rng(15);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    const int n1 = m.n_coordinates();
    const Mat D = damping_matrix(m);
    for (int t = 0; t < 5; ++t) {
      const Vec z = random_z(m, rng, a.defl);
      Vec zd = random_vec(n1, rng, 2.0);
      zd.tail(m.n_modes()) *= 0.3;
      auto Mzd = [&](const Vec& zz) { return Vec(M_of(m, zz, kPayload) * zd); };
      auto Tq = [&](const Vec& zz) { return Vec::Constant(1, 0.5 * zd.dot(M_of(m, zz, kPayload) * zd)); };
      Vec dT(n1);
      for (int j = 0; j < n1; ++j) dT[j] = fd_dir(Tq, z, Vec::Unit(n1, j), 1e-4)[0];
      const Vec expected = fd_dir(Mzd, z, zd, 1e-4) - dT + D * zd;
      const Vec got = ID(m, z, zd, Vec::Zero(n1), kPayload) - ID(m, z, Vec::Zero(n1), Vec::Zero(n1), kPayload);
      EXPECT_TRUE(vec_close(got, expected, 1e-7)) << a.name;
    }
  }
}

TEST(StateDerivative, SatisfiesEquationsOfMotion) {
  std::mt19937 rng(16);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    const int n = m.n_links(), n1 = m.n_coordinates();
    for (int t = 0; t < 8; ++t) {
      const Vec X = random_state(m, rng, a.defl, 1.0);
      const Vec tau = random_vec(n, rng, 0.5);
      const Vec Xd = f_of(m, X, tau, kPayload);
      EXPECT_EQ(Xd.head(n1), X.tail(n1));
      // M z'' + b = B tau: only the joint rows carry torque.
      Vec Btau = Vec::Zero(n1);
      Btau.head(n) = tau;
      const Vec Q = ID(m, X.head(n1), X.tail(n1), Xd.tail(n1), kPayload);
      const double scale = ID(m, X.head(n1), X.tail(n1), Vec::Zero(n1), kPayload).lpNorm<Eigen::Infinity>() + tau.lpNorm<Eigen::Infinity>();
      EXPECT_LE((Q - Btau).lpNorm<Eigen::Infinity>(), 1e-10 * scale) << a.name;
    }
  }
}

TEST(StateDerivative, PowerBalance) {
  // d/dt (T + V) along the motion = tau . theta' - z'^T D z' (uses the library's energies,
  // themselves checked against the reference above).
  std::mt19937 rng(17);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    const int n = m.n_links(), n1 = m.n_coordinates();
    const Mat D = damping_matrix(m);
    for (int t = 0; t < 5; ++t) {
      const Vec X = random_state(m, rng, a.defl, 1.0);
      const Vec tau = random_vec(n, rng, 0.5);
      const Vec Xd = f_of(m, X, tau, kPayload);
      auto E = [&](const Vec& Y) {
        return Vec::Constant(1, kinetic_energy(m, Y, kPayload) + potential_energy(m, Y.head(n1), kPayload));
      };
      const double h = 1e-3 / std::max(1.0, Xd.lpNorm<Eigen::Infinity>() / 10);
      const double dE = fd_dir(E, X, Xd, h)[0];
      const Vec zd = X.tail(n1);
      const double power = tau.dot(zd.head(n)) - zd.dot(D * zd);
      // Scale: the largest single power flow (elastic, gravity, motor) in this state.
      const double flow = (ID(m, X.head(n1), Vec::Zero(n1), Vec::Zero(n1), kPayload).cwiseProduct(zd)).lpNorm<1>() + std::abs(power);
      EXPECT_NEAR(dE, power, 1e-7 * flow) << a.name;
    }
  }
}

TEST(StateDerivativeJacobians, MatchCentralDifferences) {
  std::mt19937 rng(18);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    const int n = m.n_links(), n1 = m.n_coordinates(), ns = 2 * n1;
    DynamicsData data(m);
    for (int t = 0; t < 4; ++t) {
      const Vec X = random_state(m, rng, a.defl, 1.0);
      const Vec tau = random_vec(n, rng, 0.5);
      Vec Xd(ns), fm(ns), fI(ns);
      Mat fX(ns, ns), fT(ns, n);
      state_derivative_jacobians(m, data, X, tau, kPayload, Xd, fX, fT, fm, fI);
      SCOPED_TRACE(std::string(a.name) + " trial " + std::to_string(t));
      EXPECT_TRUE(vec_close(Xd, f_of(m, X, tau, kPayload), 1e-14));
      Vec steps = Vec::Constant(ns, 1e-4);
      steps.segment(n, n1 - n).setConstant(a.defl * 1e-2);
      const Mat fX_fd = fd_jacobian([&](const Vec& Y) { return f_of(m, Y, tau, kPayload); }, X, steps);
      // The paper arm's M has cond ~1e5 at these states: f carries round-off ~1e-12 relative,
      // which central differences turn into noise ~1e-9 of |fX| (measured; it grows as 1/h).
      // Its columns are compared on at least 1e-2 |fX| instead of 1e-3 |fX|.
      const double floor_frac = std::string(a.name) == "paper" ? 1e-2 : 1e-3;
      EXPECT_TRUE(columns_close(fX, fX_fd, 1e-6, floor_frac));
      const Mat fT_fd = fd_jacobian([&](const Vec& tt) { return f_of(m, X, tt, kPayload); }, tau, Vec::Constant(n, 1e-2));
      EXPECT_TRUE(columns_close(fT, fT_fd, 1e-7));
      auto fpl = [&](const Vec& q) { return f_of(m, X, tau, Payload{q[0], q[1]}); };
      Vec q(2);
      q << kPayload.mass, kPayload.inertia;
      // Steps where the central difference is accurate to ~1e-8 on every arm (paper arm: f
      // carries round-off from cond(M) ~ 3e4; its inertias are ~1e-4 kg m^2).
      Vec qs(2);
      qs << 1e-3, 2e-5;
      const Mat fp_fd = fd_jacobian(fpl, q, qs);
      EXPECT_TRUE(vec_close(fm, fp_fd.col(0), 1e-6));
      EXPECT_TRUE(vec_close(fI, fp_fd.col(1), 1e-6));
      // Kinematic rows: d z'/dX = [0 I], no torque or payload influence.
      EXPECT_EQ(fX.topLeftCorner(n1, n1), Mat::Zero(n1, n1));
      EXPECT_EQ(fX.topRightCorner(n1, n1), Mat::Identity(n1, n1));
      EXPECT_EQ(fT.topRows(n1), Mat::Zero(n1, n));
      EXPECT_EQ(fm.head(n1), Vec::Zero(n1));
    }
  }
}

TEST(StaticStiffness, MatchesFiniteDifferenceOfStaticForces) {
  std::mt19937 rng(19);
  for (const auto& a : arms()) {
    ArmParams p = a.params;
    p.gravity = Vec2(0.4, -9.81);
    ArmModel m(p);
    const int n1 = m.n_coordinates();
    const Vec z = random_z(m, rng, a.defl);
    Mat K(n1, n1);
    static_stiffness(m, z, kPayload, K);
    const Vec zero = Vec::Zero(n1);
    const Mat K_fd = fd_jacobian([&](const Vec& zz) { return ID(m, zz, zero, zero, kPayload); }, z,
                                 Vec::Constant(n1, 1e-4));
    EXPECT_TRUE(columns_close(K, K_fd, 1e-7)) << a.name;
  }
}

// ---------------------------------------------------------------------------------------
// Rigid links against closed forms (docs/method.md §1.5, check (a)).

TEST(RigidLink, MatchesClosedFormPendulum) {
  // One rigid rod (length L, mass m = mu L) pivoting at its hub, with hub inertia J_h,
  // tip mass m_t = m_e + m_p and tip inertia I_t = I_e + I_p, in gravity g:
  //   J theta'' = tau + a (-g_x sin theta + g_y cos theta),
  //   J = m L^2/3 + J_h + m_t L^2 + I_t,  a = m L/2 + m_t L,  V = -a (g_x cos theta + g_y sin theta).
  ArmParams p;
  const double L = 0.7, mu = 1.3, Jh = 0.02, me = 0.25, Ie = 0.003;
  p.links.push_back(link(L, mu, 50.0, 0, /*hub_mass (at the base: no effect)*/ 2.0, Jh, 0.1));
  p.tip_mass = me;
  p.tip_inertia = Ie;
  p.gravity = Vec2(1.2, -9.81);
  ArmModel model(p);
  ASSERT_EQ(model.n_coordinates(), 1);
  const Payload pl{0.4, 0.002};
  const double mr = mu * L, mt = me + pl.mass, It = Ie + pl.inertia;
  const double J = mr * L * L / 3 + Jh + mt * L * L + It, a = mr * L / 2 + mt * L;
  const Vec2 g = p.gravity;
  std::mt19937 rng(20);
  DynamicsData data(model);
  for (int t = 0; t < 10; ++t) {
    Vec X = random_vec(2, rng, 3.0), tau = random_vec(1, rng, 2.0);
    const double th = X[0], thd = X[1];
    const double acc = (tau[0] + a * (-g[0] * std::sin(th) + g[1] * std::cos(th))) / J;
    Vec Xd(2);
    state_derivative(model, data, X, tau, pl, Xd);
    EXPECT_NEAR(Xd[0], thd, 1e-15);
    EXPECT_NEAR(Xd[1], acc, 1e-12 * (std::abs(acc) + 1));
    EXPECT_NEAR(M_of(model, X.head(1), pl)(0, 0), J, 1e-14 * J);
    EXPECT_NEAR(kinetic_energy(model, X, pl), 0.5 * J * thd * thd, 1e-14 * J * thd * thd);
    EXPECT_NEAR(potential_energy(model, X.head(1), pl), -a * (g[0] * std::cos(th) + g[1] * std::sin(th)), 1e-12 * a * 10);
    // Velocity terms of a single rigid link vanish.
    EXPECT_NEAR(ID(model, X.head(1), X.tail(1), Vec::Zero(1), pl)[0],
                ID(model, X.head(1), Vec::Zero(1), Vec::Zero(1), pl)[0], 1e-12);
  }
  // Small oscillations about the hanging equilibrium theta* = atan2(g_y, g_x): w = sqrt(a |g| / J).
  Vec zstar(1);
  zstar << std::atan2(g[1], g[0]);
  EXPECT_NEAR(max_natural_frequency(model, zstar, pl), std::sqrt(a * g.norm() / J), 1e-10);
  Mat K(1, 1);
  static_stiffness(model, zstar, pl, K);
  EXPECT_NEAR(K(0, 0), a * g.norm(), 1e-10);
  // Without gravity a rigid free joint has no restoring force.
  p.gravity = Vec2::Zero();
  EXPECT_NEAR(max_natural_frequency(ArmModel(p), zstar, pl), 0.0, 1e-12);
}

TEST(RigidTwoLink, MatchesClosedFormDynamics) {
  ArmParams p;
  const double L1 = 0.8, L2 = 0.55, mu1 = 1.1, mu2 = 0.7, Jh1 = 0.015, Jh2 = 0.008, mh2 = 0.35;
  p.links.push_back(link(L1, mu1, 10.0, 0, 0.9, Jh1));
  p.links.push_back(link(L2, mu2, 10.0, 0, mh2, Jh2));
  p.tip_mass = 0.2;
  p.tip_inertia = 0.004;
  p.gravity = Vec2(-0.8, -9.81);
  ArmModel model(p);
  const Payload pl{0.3, 0.001};
  const double m1 = mu1 * L1, m2 = mu2 * L2, mt = p.tip_mass + pl.mass, It = p.tip_inertia + pl.inertia;
  const double a1 = m1 * L1 / 2 + (m2 + mh2 + mt) * L1, a2 = m2 * L2 / 2 + mt * L2;
  const double I2 = m2 * L2 * L2 / 3 + Jh2 + mt * L2 * L2 + It;
  const double I1 = m1 * L1 * L1 / 3 + Jh1 + (m2 + mh2 + mt) * L1 * L1;
  const Vec2 g = p.gravity;
  std::mt19937 rng(21);
  for (int t = 0; t < 10; ++t) {
    const Vec q = random_vec(2, rng, kPi), qd = random_vec(2, rng, 2.0), qdd = random_vec(2, rng, 5.0);
    const double c2 = std::cos(q[1]), s2 = std::sin(q[1]);
    Mat M(2, 2);
    M(0, 0) = I1 + I2 + 2 * a2 * L1 * c2;
    M(0, 1) = M(1, 0) = I2 + a2 * L1 * c2;
    M(1, 1) = I2;
    const double h = a2 * L1 * s2;
    Vec c(2);
    c << -h * (2 * qd[0] * qd[1] + qd[1] * qd[1]), h * qd[0] * qd[0];
    auto perp = [](double A) { return Vec2(-std::sin(A), std::cos(A)); };
    Vec G(2);
    G << -g.dot(a1 * perp(q[0]) + a2 * perp(q[0] + q[1])), -g.dot(a2 * perp(q[0] + q[1]));
    const Vec expected = M * qdd + c + G;
    EXPECT_TRUE(columns_close(M_of(model, q, pl), M, 1e-13, 1.0));
    EXPECT_TRUE(vec_close(ID(model, q, qd, qdd, pl), expected, 1e-12));
    // Tip position and orientation.
    const Vec2 tip(L1 * std::cos(q[0]) + L2 * std::cos(q[0] + q[1]), L1 * std::sin(q[0]) + L2 * std::sin(q[0] + q[1]));
    EXPECT_NEAR((tip_position(model, q) - tip).norm(), 0.0, 1e-14);
    EXPECT_NEAR(tip_angle(model, q), q[0] + q[1], 1e-15);
  }
}

// ---------------------------------------------------------------------------------------
// Linearised frequencies (docs/method.md §1.5, check (c)): hub locked = the modal sub-block at z = 0.

namespace {
Eigen::VectorXd locked_frequencies(const ArmModel& m, const Payload& pl) {
  const int n1 = m.n_coordinates(), n = m.n_links();
  const Vec z = Vec::Zero(n1);
  Mat M(n1, n1), K(n1, n1);
  mass_matrix(m, z, pl, M);
  static_stiffness(m, z, pl, K);
  Mat Mm = M.bottomRightCorner(n1 - n, n1 - n), Km = K.bottomRightCorner(n1 - n, n1 - n);
  Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(0.5 * (Km + Km.transpose()), Mm, Eigen::EigenvaluesOnly);
  return es.eigenvalues().cwiseSqrt();
}

// Clamped beam with tip mass ratio r = m_t/(mu L): 1 + cos b cosh b + r b (cos b sinh b - sin b cosh b) = 0.
double clamped_mass_root(double r) {
  auto f = [r](double b) {
    return (1 + std::cos(b) * std::cosh(b) + r * b * (std::cos(b) * std::sinh(b) - std::sin(b) * std::cosh(b))) / std::cosh(b);
  };
  double lo = 0.3, hi = 1.875104068711961;  // f(lo) > 0, f(hi) < 0 for r > 0
  EXPECT_GT(f(lo), 0);
  EXPECT_LT(f(hi), 0);
  for (int it = 0; it < 200; ++it) {
    const double mid = 0.5 * (lo + hi);
    (f(mid) > 0 ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}
}  // namespace

TEST(LinearisedFrequencies, HubLockedClampedFreeAreExact) {
  for (int N : {1, 3, 6}) {
    ArmParams p;
    const double L = 0.9, mu = 0.5, EI = 8.0;
    p.links.push_back(link(L, mu, EI, N, 0.3, 0.01));
    ArmModel m(p);
    const Vec w = locked_frequencies(m, Payload{});
    for (int k = 0; k < N; ++k) {
      const double ref = std::pow(clamped_free_root(k + 1), 2) * std::sqrt(EI / (mu * std::pow(L, 4)));
      EXPECT_NEAR(w[k], ref, 1e-9 * ref) << "N = " << N << " k = " << k + 1;
    }
    // A free joint with a very heavy hub behaves as locked.
    p.links[0].hub_inertia = 1e7;
    const double wmax = max_natural_frequency(ArmModel(p), Vec::Zero(N + 1), Payload{});
    const double ref = std::pow(clamped_free_root(N), 2) * std::sqrt(EI / (mu * std::pow(L, 4)));
    EXPECT_NEAR(wmax, ref, 1e-6 * ref) << "N = " << N;
  }
}

TEST(LinearisedFrequencies, TipMassConvergesToClampedMassRoot) {
  const double L = 1.05, mu = 0.6, EI = 5.0, mt = 0.25;
  const double b = clamped_mass_root(mt / (mu * L));
  const double exact = b * b * std::sqrt(EI / (mu * std::pow(L, 4)));
  double prev = INFINITY;
  for (int N = 1; N <= 8; ++N) {
    ArmParams p;
    p.links.push_back(link(L, mu, EI, N));
    p.tip_mass = 0.1;
    ArmModel m(p);
    const double w1 = locked_frequencies(m, Payload{mt - 0.1, 0.0})[0];  // payload adds to m_e
    // Rayleigh-Ritz: an upper bound that decreases with N.
    EXPECT_GE(w1, exact * (1 - 1e-12)) << "N = " << N;
    EXPECT_LE(w1, prev * (1 + 1e-12)) << "N = " << N;
    prev = w1;
  }
  EXPECT_NEAR(prev, exact, 1e-4 * exact);
}

// ---------------------------------------------------------------------------------------
// Kinematics and tip deviation (docs/method.md §1.2, §4.3).

TEST(Kinematics, MatchReferenceAndJacobian) {
  std::mt19937 rng(22);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    const int n = m.n_links(), n1 = m.n_coordinates(), jp = 2 * n * kQ, ja = jp + 2 * (n + 1);
    for (int t = 0; t < 5; ++t) {
      const Vec z = random_z(m, rng, a.defl);
      const Vec c = ref_config(m, z);
      const Mat P = joint_positions(m, z);
      ASSERT_EQ(P.rows(), 2);
      ASSERT_EQ(P.cols(), n + 1);
      for (int i = 0; i <= n; ++i) EXPECT_NEAR((P.col(i) - c.segment<2>(jp + 2 * i)).norm(), 0.0, 1e-14) << a.name;
      EXPECT_NEAR((tip_position(m, z) - c.segment<2>(jp + 2 * n)).norm(), 0.0, 1e-14);
      EXPECT_NEAR(tip_angle(m, z), c[ja + n], 1e-14);
      const Mat J = tip_jacobian(m, z);
      const Mat J_fd = fd_jacobian([&](const Vec& zz) { return Vec(tip_position(m, zz)); }, z, Vec::Constant(n1, 1e-4));
      EXPECT_TRUE(columns_close(J, J_fd, 1e-9)) << a.name;
      // link_shape: first and last samples of link i are joints i and i+1.
      const int S = 7;
      const Mat shape = link_shape(m, z, S);
      ASSERT_EQ(shape.cols(), n * S);
      for (int i = 0; i < n; ++i) {
        EXPECT_NEAR((shape.col(i * S) - P.col(i)).norm(), 0.0, 1e-14);
        EXPECT_NEAR((shape.col(i * S + S - 1) - P.col(i + 1)).norm(), 0.0, 1e-13);
      }
    }
  }
}

TEST(TipDeviation, ZeroWithoutDeflectionAndJacobianMatchesFD) {
  std::mt19937 rng(23);
  for (const auto& a : arms()) {
    ArmModel m(a.params);
    const int n = m.n_links(), n1 = m.n_coordinates();
    Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, n1);
    for (int t = 0; t < 5; ++t) {
      Vec z = random_z(m, rng, a.defl);
      Vec zr = z;
      zr.tail(n1 - n).setZero();
      // Zero deltas: exactly the rigid pose.
      const Vec2 d0 = tip_deviation(m, zr, J);
      EXPECT_EQ(d0, Vec2::Zero()) << a.name;
      const Vec2 d = tip_deviation(m, z, J);
      EXPECT_NEAR((d - (tip_position(m, z) - tip_position(m, zr))).norm(), 0.0, 1e-15) << a.name;
      EXPECT_GT(d.norm(), 0.0);
      auto dev = [&](const Vec& zz) {
        Eigen::Matrix<double, 2, Eigen::Dynamic> Jt(2, n1);
        return Vec(tip_deviation(m, zz, Jt));
      };
      const Mat J_fd = fd_jacobian(dev, z, Vec::Constant(n1, 1e-4));
      EXPECT_TRUE(columns_close(J, J_fd, 1e-8, 1e-6)) << a.name;
      // At zero deflection the deviation does not depend on the joint angles.
      tip_deviation(m, zr, J);
      EXPECT_LE(J.leftCols(n).norm(), 1e-15) << a.name;
    }
  }
}

// ---------------------------------------------------------------------------------------
// Input validation: std::invalid_argument, never UB.

TEST(DynamicsInputs, WrongSizesAndNonFiniteThrow) {
  ArmModel m(two_link_params());
  const int n = m.n_links(), n1 = m.n_coordinates(), ns = m.n_state();
  DynamicsData data(m);
  const Vec z = Vec::Zero(n1), X = Vec::Zero(ns), tau = Vec::Zero(n);
  Vec znan = z, Xnan = X, taunan = tau;
  znan[n1 - 1] = kNaN;
  Xnan[ns - 1] = kNaN;
  taunan[0] = INFINITY;
  Mat M(n1, n1), Mbad(n1, n1 + 1), K(n1, n1);
  Vec Q(n1), Qbad(n1 + 1), Xd(ns), Xdbad(ns - 1), fm(ns), fI(ns);
  Mat fX(ns, ns), fT(ns, n), fXbad(ns, ns - 1), fTbad(ns, n + 1);
  Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, n1), Jbad(2, n1 - 1);
  const Vec zshort = Vec::Zero(n1 - 1), Xlong = Vec::Zero(ns + 1);

  EXPECT_THROW(mass_matrix(m, zshort, Payload{}, M), std::invalid_argument);
  EXPECT_THROW(mass_matrix(m, z, Payload{}, Mbad), std::invalid_argument);
  EXPECT_THROW(mass_matrix(m, znan, Payload{}, M), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, zshort, z, z, Payload{}, Q), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, z, zshort, z, Payload{}, Q), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, z, z, zshort, Payload{}, Q), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, z, z, z, Payload{}, Qbad), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, znan, z, z, Payload{}, Q), std::invalid_argument);
  EXPECT_THROW(static_stiffness(m, zshort, Payload{}, K), std::invalid_argument);
  EXPECT_THROW(static_stiffness(m, znan, Payload{}, K), std::invalid_argument);
  EXPECT_THROW(static_stiffness(m, z, Payload{}, Mbad), std::invalid_argument);
  EXPECT_THROW(mass_matrix(m, z, Payload{-1.0, 0}, M), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, z, znan, z, Payload{}, Q), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, z, z, znan, Payload{}, Q), std::invalid_argument);
  EXPECT_THROW(inverse_dynamics(m, z, z, z, Payload{0, kNaN}, Q), std::invalid_argument);
  EXPECT_THROW(potential_energy(m, znan, Payload{}), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, Xlong, tau, Payload{}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, Xnan, tau, Payload{}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, Vec::Zero(n + 1), Payload{}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, taunan, Payload{}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, tau, Payload{}, Xdbad), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, tau, Payload{-0.1, 0}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, tau, Payload{kNaN, 0}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, tau, Payload{0, -1e-3}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative(m, data, X, tau, Payload{0, INFINITY}, Xd), std::invalid_argument);
  EXPECT_THROW(state_derivative_jacobians(m, data, X, tau, Payload{}, Xd, fXbad, fT, fm, fI), std::invalid_argument);
  EXPECT_THROW(state_derivative_jacobians(m, data, X, tau, Payload{}, Xd, fX, fTbad, fm, fI), std::invalid_argument);
  EXPECT_THROW(state_derivative_jacobians(m, data, X, tau, Payload{}, Xd, fX, fT, Xdbad, fI), std::invalid_argument);
  EXPECT_THROW(state_derivative_jacobians(m, data, Xnan, tau, Payload{}, Xd, fX, fT, fm, fI), std::invalid_argument);
  EXPECT_THROW(state_derivative_jacobians(m, data, X, taunan, Payload{}, Xd, fX, fT, fm, fI), std::invalid_argument);
  EXPECT_THROW(kinetic_energy(m, Xlong, Payload{}), std::invalid_argument);
  EXPECT_THROW(kinetic_energy(m, Xnan, Payload{}), std::invalid_argument);
  EXPECT_THROW(potential_energy(m, zshort, Payload{}), std::invalid_argument);
  EXPECT_THROW(joint_positions(m, zshort), std::invalid_argument);
  EXPECT_THROW(tip_position(m, zshort), std::invalid_argument);
  EXPECT_THROW(tip_jacobian(m, zshort), std::invalid_argument);
  EXPECT_THROW(tip_angle(m, zshort), std::invalid_argument);
  EXPECT_THROW(tip_deviation(m, zshort, J), std::invalid_argument);
  EXPECT_THROW(tip_deviation(m, z, Jbad), std::invalid_argument);
  EXPECT_THROW(link_shape(m, zshort, 5), std::invalid_argument);
  EXPECT_THROW(link_shape(m, z, 1), std::invalid_argument);
  // A valid call right after the failures still works (no corrupted buffers).
  EXPECT_NO_THROW(state_derivative(m, data, X, tau, Payload{}, Xd));
  EXPECT_TRUE(Xd.allFinite());
}
