// Model tests (docs/method.md §1): clamped-free roots, mode shapes, per-link modal integrals, parameter
// validation. References are computed independently here (long-double closed forms,
// bisection, own quadrature), never with the code under test.
#include <cmath>
#include <stdexcept>
#include <vector>

#include "test_util.hpp"

using namespace flexdlcc;
using namespace flexdlcc_test;

namespace {

// g(x) = cos x + 1/cosh x: the same zeros as 1 + cos x cosh x, well scaled for large x.
long double freq_eq(long double x) { return std::cos(x) + 1.0L / std::cosh(x); }

// k-th root by bisection in long double on the window (2k-1) pi/2 +- 0.4, which holds
// exactly one root (cos has slope magnitude >= 0.92 there and 1/cosh x is tiny and flat).
long double bisect_root(int k) {
  const long double c = (2 * k - 1) * 3.14159265358979323846264338327950288L / 2;
  long double a = c - 0.4L, b = c + 0.4L;
  long double fa = freq_eq(a);
  EXPECT_LT(fa * freq_eq(b), 0) << "no sign change for k = " << k;
  for (int it = 0; it < 200; ++it) {
    long double m = 0.5L * (a + b), fm = freq_eq(m);
    if ((fm < 0) == (fa < 0)) {
      a = m;
      fa = fm;
    } else {
      b = m;
    }
  }
  return 0.5L * (a + b);
}

// Closed form of docs/method.md §1.1 in long double: phi(x) = cosh bx - cos bx - s (sinh bx - sin bx),
// normalised to phi(L) = 1. Good to ~1e-12 for bL up to ~18 (k <= 6).
struct RefShape {
  long double b, L, s, norm;
  RefShape(long double bL, long double L_) : b(bL / L_), L(L_) {
    s = (std::cosh(bL) + std::cos(bL)) / (std::sinh(bL) + std::sin(bL));
    norm = 1;
    norm = 1 / raw(L, 0);
  }
  long double raw(long double x, int d) const {
    long double bx = b * x;
    switch (d) {
      case 0: return std::cosh(bx) - std::cos(bx) - s * (std::sinh(bx) - std::sin(bx));
      case 1: return b * (std::sinh(bx) + std::sin(bx) - s * (std::cosh(bx) - std::cos(bx)));
      default: return b * b * (std::cosh(bx) + std::cos(bx) - s * (std::sinh(bx) + std::sin(bx)));
    }
  }
  double operator()(double x, int d) const { return static_cast<double>(norm * raw(x, d)); }
};

// 5-point Gauss-Legendre on [a, b] with `panels` equal panels.
template <class F>
double quad(F f, double a, double b, int panels = 48) {
  static const double xg[5] = {-0.9061798459386640, -0.5384693101056831, 0.0, 0.5384693101056831,
                               0.9061798459386640};
  static const double wg[5] = {0.2369268850561891, 0.4786286704993665, 0.5688888888888889,
                               0.4786286704993665, 0.2369268850561891};
  double sum = 0;
  for (int p = 0; p < panels; ++p) {
    double lo = a + (b - a) * p / panels, hi = a + (b - a) * (p + 1) / panels;
    for (int q = 0; q < 5; ++q) sum += 0.5 * (hi - lo) * wg[q] * f(0.5 * (lo + hi) + 0.5 * (hi - lo) * xg[q]);
  }
  return sum;
}

const double kSpecRoots[4] = {1.87510407, 4.69409113, 7.85475744, 10.99554073};

}  // namespace

TEST(ClampedFreeRoots, SatisfyFrequencyEquation) {
  double prev = 0;
  for (int k = 1; k <= kMaxModesPerLink; ++k) {
    const double x = clamped_free_root(k);
    // 1 + cos x cosh x = 0  <=>  cos x + sech x = 0; residual at round-off of x.
    EXPECT_LE(std::abs(std::cos(x) + 1 / std::cosh(x)), 4e-16 * x) << "k = " << k;
    if (k <= 4) {
      EXPECT_LE(std::abs(1 + std::cos(x) * std::cosh(x)), 1e-14 * std::cosh(x)) << "k = " << k;
    }
    // It is the k-th root: inside the k-th window around (2k-1) pi / 2, increasing.
    EXPECT_LT(std::abs(x - (2 * k - 1) * kPi / 2), 0.31) << "k = " << k;
    EXPECT_GT(x, prev);
    prev = x;
  }
}

TEST(ClampedFreeRoots, MatchSpecValuesAndAsymptotics) {
  for (int k = 1; k <= 4; ++k) EXPECT_NEAR(clamped_free_root(k), kSpecRoots[k - 1], 6e-9) << "k = " << k;
  // Beyond the fourth root, x_k = (2k-1) pi/2 + O(2 e^{-x_k}) (docs/method.md §1.1: "to double precision").
  for (int k = 5; k <= kMaxModesPerLink; ++k) {
    const double c = (2 * k - 1) * kPi / 2;
    EXPECT_LE(std::abs(clamped_free_root(k) - c), 2.2 * std::exp(-c) + 4e-16 * c) << "k = " << k;
  }
}

TEST(ClampedFreeRoots, MatchIndependentBisection) {
  for (int k = 1; k <= kMaxModesPerLink; ++k) {
    const long double ref = bisect_root(k);
    EXPECT_NEAR(clamped_free_root(k), static_cast<double>(ref), 4e-16 * static_cast<double>(ref)) << "k = " << k;
  }
}

TEST(ClampedFreeRoots, RejectBadIndex) {
  EXPECT_THROW(clamped_free_root(0), std::invalid_argument);
  EXPECT_THROW(clamped_free_root(-3), std::invalid_argument);
}

TEST(ModeShape, BoundaryConditionsAllModes) {
  for (double L : {0.3, 1.05, 2.5}) {
    for (int k = 1; k <= kMaxModesPerLink; ++k) {
      const double beta = clamped_free_root(k) / L;
      ModeShape m{beta, L};
      SCOPED_TRACE("L = " + std::to_string(L) + ", k = " + std::to_string(k));
      // Clamped root: phi(0) = phi'(0) = 0. Normalised tip: phi(L) = 1.
      EXPECT_NEAR(m.value(0), 0.0, 1e-12);
      EXPECT_NEAR(m.slope(0), 0.0, 1e-12 * beta);
      EXPECT_NEAR(m.value(L), 1.0, 1e-12);
      // Free tip: no moment phi''(L) = 0 and no shear phi'''(L) = 0 (phi''' by central FD).
      EXPECT_NEAR(m.curvature(L), 0.0, 1e-10 * beta * beta);
      const double h = 1e-4 / beta;
      const double third = fd_derivative([&](double t) { return m.curvature(t); }, L, h);
      EXPECT_NEAR(third, 0.0, 1e-8 * beta * beta * beta);
      // Bounded: the normalised shape never exceeds the tip value by much (|phi| <= ~1.4).
      for (int q = 0; q <= 50; ++q) EXPECT_LE(std::abs(m.value(L * q / 50)), 1.5);
    }
  }
}

TEST(ModeShape, MatchesClosedFormLowModes) {
  for (double L : {0.5, 1.05}) {
    for (int k = 1; k <= 6; ++k) {
      const long double bL = bisect_root(k);
      RefShape ref(bL, L);
      ModeShape m{static_cast<double>(bL / L), L};
      const double b = static_cast<double>(bL / L);
      for (int q = 0; q <= 20; ++q) {
        const double x = L * q / 20;
        SCOPED_TRACE("L = " + std::to_string(L) + ", k = " + std::to_string(k) + ", x = " + std::to_string(x));
        EXPECT_NEAR(m.value(x), ref(x, 0), 1e-11);
        EXPECT_NEAR(m.slope(x), ref(x, 1), 1e-11 * b);
        EXPECT_NEAR(m.curvature(x), ref(x, 2), 1e-11 * b * b);
      }
    }
  }
}

TEST(ModeShape, DerivativesAndBeamEquation) {
  const double L = 0.9;
  for (int k = 1; k <= kMaxModesPerLink; ++k) {
    const double b = clamped_free_root(k) / L;
    ModeShape m{b, L};
    const double h = 1e-3 / b;
    for (int q = 1; q < 20; ++q) {
      const double x = L * q / 20;
      SCOPED_TRACE("k = " + std::to_string(k) + ", x = " + std::to_string(x));
      EXPECT_NEAR(fd_derivative([&](double t) { return m.value(t); }, x, h), m.slope(x), 1e-8 * b);
      EXPECT_NEAR(fd_derivative([&](double t) { return m.slope(t); }, x, h), m.curvature(x), 1e-8 * b * b);
      // Euler-Bernoulli: phi'''' = beta^4 phi (second difference of phi'').
      const double hh = 1e-2 / b;
      const double d4phi = fd_second_derivative([&](double t) { return m.curvature(t); }, x, hh);
      EXPECT_NEAR(d4phi, std::pow(b, 4) * m.value(x), 1e-7 * std::pow(b, 4));
    }
  }
}

TEST(LinkModel, IntegralsMatchIndependentQuadrature) {
  ArmParams a;
  a.links.push_back(link(1.3, 0.7, 12.0, 6, 0.2, 0.01, 0.05));
  ArmModel model(a);
  const LinkModel& lm = model.link(0);
  const double L = 1.3, mu = 0.7, EI = 12.0;
  ASSERT_EQ(lm.shapes.size(), 6u);
  EXPECT_NEAR(lm.mass, mu * L, 1e-14);
  EXPECT_NEAR(lm.Sx, mu * L * L / 2, 1e-14);
  EXPECT_NEAR(lm.Ixx, mu * L * L * L / 3, 1e-14);
  for (int k = 0; k < 6; ++k) {
    const long double bL = bisect_root(k + 1);
    RefShape ref(bL, L);
    SCOPED_TRACE("k = " + std::to_string(k + 1));
    EXPECT_NEAR(lm.shapes[k].beta, static_cast<double>(bL / L), 1e-14 * static_cast<double>(bL / L));
    EXPECT_DOUBLE_EQ(lm.shapes[k].L, L);
    const double S = quad([&](double x) { return mu * ref(x, 0); }, 0, L);
    const double Sx = quad([&](double x) { return mu * x * ref(x, 0); }, 0, L);
    EXPECT_NEAR(lm.S[k], S, 1e-11 * mu * L);
    EXPECT_NEAR(lm.Sxk[k], Sx, 1e-11 * mu * L * L);
    EXPECT_NEAR(lm.tip_slope[k], ref(L, 1), 1e-11 * ref.b);
    const double omega = static_cast<double>(bL * bL) * std::sqrt(EI / (mu * std::pow(L, 4)));
    EXPECT_NEAR(lm.omega[k], omega, 1e-13 * omega);
    EXPECT_NEAR(lm.damping[k], 2 * 0.05 * omega * lm.Mphi(k, k), 1e-13 * omega * mu * L);
    for (int l = 0; l < 6; ++l) {
      const long double bL2 = bisect_root(l + 1);
      RefShape ref2(bL2, L);
      const double M = quad([&](double x) { return mu * ref(x, 0) * ref2(x, 0); }, 0, L);
      const double K = quad([&](double x) { return EI * ref(x, 2) * ref2(x, 2); }, 0, L);
      EXPECT_NEAR(lm.Mphi(k, l), M, 1e-11 * mu * L);
      EXPECT_NEAR(lm.K(k, l), K, 1e-11 * std::sqrt(lm.K(k, k) * lm.K(l, l)));
    }
  }
}

TEST(LinkModel, ModalMassDiagonalAndStiffnessRatioAllModes) {
  for (double L : {0.4, 1.05, 3.0}) {
    ArmParams a;
    const double mu = 0.35, EI = 7.5;
    a.links.push_back(link(L, mu, EI, kMaxModesPerLink));
    ArmModel model(a);
    const LinkModel& lm = model.link(0);
    ASSERT_EQ(lm.Mphi.rows(), kMaxModesPerLink);
    for (int k = 0; k < kMaxModesPerLink; ++k) {
      SCOPED_TRACE("L = " + std::to_string(L) + ", k = " + std::to_string(k + 1));
      // With phi(L) = 1 the clamped-free modal mass is mu L / 4 exactly (int phi_raw^2 = L, phi_raw(L) = +-2).
      EXPECT_NEAR(lm.Mphi(k, k), mu * L / 4, 1e-11 * mu * L);
      const double bL = clamped_free_root(k + 1);
      const double w = bL * bL * std::sqrt(EI / (mu * std::pow(L, 4)));
      EXPECT_NEAR(lm.omega[k], w, 1e-13 * w);
      EXPECT_NEAR(lm.K(k, k) / lm.Mphi(k, k), w * w, 1e-10 * w * w);
      for (int l = 0; l < kMaxModesPerLink; ++l) {
        if (l == k) continue;
        // Orthogonality of the eigenfunctions in mass and in stiffness.
        EXPECT_NEAR(lm.Mphi(k, l), 0.0, 1e-11 * mu * L) << "l = " << l + 1;
        EXPECT_NEAR(lm.K(k, l), 0.0, 1e-11 * std::sqrt(lm.K(k, k) * lm.K(l, l))) << "l = " << l + 1;
      }
      EXPECT_NEAR(lm.Mphi(k, 0), lm.Mphi(0, k), 1e-15);
    }
  }
}

TEST(ArmModel, CoordinateLayout) {
  ArmModel m(three_link_params());
  EXPECT_EQ(m.n_links(), 3);
  EXPECT_EQ(m.n_coordinates(), 3 + 1 + 0 + 2);
  EXPECT_EQ(m.n_state(), 12);
  EXPECT_EQ(m.n_modes(), 3);
  EXPECT_EQ(m.link(0).first_mode, 3);
  EXPECT_EQ(m.link(1).first_mode, 4);
  EXPECT_EQ(m.link(2).first_mode, 4);
  EXPECT_EQ(m.link(1).Mphi.rows(), 0);
  EXPECT_EQ(m.link(2).S.size(), 2);
  EXPECT_TRUE(m.has_gravity());
  EXPECT_DOUBLE_EQ(m.tip_mass(), 0.15);
  EXPECT_DOUBLE_EQ(m.tip_inertia(), 0.002);
  EXPECT_FALSE(ArmModel(paper_params()).has_gravity());
}

TEST(ArmModel, RejectsBadParameters) {
  auto expect_bad = [](auto mutate, const char* what) {
    ArmParams a = two_link_params();
    mutate(a);
    EXPECT_THROW(ArmModel{a}, std::invalid_argument) << what;
  };
  expect_bad([](ArmParams& a) { a.links.clear(); }, "no links");
  expect_bad([](ArmParams& a) { a.links[0].length = 0; }, "zero length");
  expect_bad([](ArmParams& a) { a.links[1].length = -1; }, "negative length");
  expect_bad([](ArmParams& a) { a.links[0].length = kNaN; }, "NaN length");
  expect_bad([](ArmParams& a) { a.links[0].length = INFINITY; }, "inf length");
  expect_bad([](ArmParams& a) { a.links[0].mass_per_length = 0; }, "zero mu");
  expect_bad([](ArmParams& a) { a.links[1].mass_per_length = kNaN; }, "NaN mu");
  expect_bad([](ArmParams& a) { a.links[0].EI = -2; }, "negative EI");
  expect_bad([](ArmParams& a) { a.links[0].EI = kNaN; }, "NaN EI");
  expect_bad([](ArmParams& a) { a.links[0].modes = -1; }, "negative modes");
  expect_bad([](ArmParams& a) { a.links[0].modes = kMaxModesPerLink + 1; }, "too many modes");
  expect_bad([](ArmParams& a) { a.links[1].hub_mass = -0.1; }, "negative hub mass");
  expect_bad([](ArmParams& a) { a.links[1].hub_inertia = kNaN; }, "NaN hub inertia");
  expect_bad([](ArmParams& a) { a.links[0].damping_ratio = -0.01; }, "negative damping");
  expect_bad([](ArmParams& a) { a.tip_mass = -1; }, "negative tip mass");
  expect_bad([](ArmParams& a) { a.tip_inertia = kNaN; }, "NaN tip inertia");
  expect_bad([](ArmParams& a) { a.gravity = Vec2(0, kNaN); }, "NaN gravity");
  expect_bad([](ArmParams& a) { a.gravity = Vec2(INFINITY, 0); }, "inf gravity");
  // Valid edge cases construct.
  ArmParams ok = two_link_params();
  ok.links[0].modes = 0;
  ok.links[1].modes = kMaxModesPerLink;
  ok.tip_mass = 0;
  EXPECT_NO_THROW(ArmModel{ok});
}

// Clamped-mass modes (docs/method.md §1.1): a link clamped at its root carrying a rigid body
// of mass M_t and inertia J_t at its tip. References: the literature value of the first two
// roots at M_t = mu L (1.24792, 4.03114), the tip's boundary conditions, and orthogonality of
// the eigenfunctions in the mass and stiffness that include the body.
TEST(ClampedMassRoots, LiteratureValuesAndLimits) {
  EXPECT_NEAR(clamped_mass_root(1, 1.0, 0.0), 1.24792, 5e-6);
  EXPECT_NEAR(clamped_mass_root(2, 1.0, 0.0), 4.03114, 5e-6);
  for (int k = 1; k <= 8; ++k) {
    EXPECT_EQ(clamped_mass_root(k, 0.0, 0.0), clamped_free_root(k));
    // A tiny body: the clamped-free root; each root falls as the body grows.
    EXPECT_NEAR(clamped_mass_root(k, 1e-9, 0.0), clamped_free_root(k), 1e-6);
    EXPECT_LT(clamped_mass_root(k, 0.5, 0.0), clamped_free_root(k));
    EXPECT_LT(clamped_mass_root(k, 2.0, 0.0), clamped_mass_root(k, 0.5, 0.0));
    EXPECT_LT(clamped_mass_root(k, 0.5, 0.1), clamped_mass_root(k, 0.5, 0.0));
  }
  // A heavy body: the first root tends to that of a massless spring, x^4 = 3 / ratio.
  EXPECT_NEAR(clamped_mass_root(1, 1e4, 0.0), std::pow(3.0 / 1e4, 0.25), 1e-4 * std::pow(3.0 / 1e4, 0.25));
  EXPECT_THROW(clamped_mass_root(0, 1.0, 0.0), std::invalid_argument);
  EXPECT_THROW(clamped_mass_root(1, -1.0, 0.0), std::invalid_argument);
  EXPECT_THROW(clamped_mass_root(1, 1.0, std::nan("")), std::invalid_argument);
}

TEST(ClampedMassModes, TipConditionsAndOrthogonalityWithTheBody) {
  const double L = 0.9, mu = 0.8, EI = 12.0;
  for (double rm : {0.3, 1.0, 4.0})
    for (double rj : {0.0, 0.02, 0.3}) {
      ArmParams a;
      LinkParams p = link(L, mu, EI, 8);
      p.shape_tip_mass = rm * mu * L;
      p.shape_tip_inertia = rj * mu * L * L * L;
      a.links.push_back(p);
      ArmModel model(a);
      const LinkModel& lm = model.link(0);
      const int N = 8;
      // Mass and stiffness of the clamped link with its body.
      Mat M = lm.Mphi, K = lm.K;
      for (int k = 0; k < N; ++k)
        for (int l = 0; l < N; ++l)
          M(k, l) += p.shape_tip_mass * lm.shapes[k].value(L) * lm.shapes[l].value(L) +
                     p.shape_tip_inertia * lm.tip_slope[k] * lm.tip_slope[l];
      for (int k = 0; k < N; ++k) {
        SCOPED_TRACE("rm = " + std::to_string(rm) + ", rj = " + std::to_string(rj) + ", k = " + std::to_string(k + 1));
        const ModeShape& s = lm.shapes[k];
        const double w2 = lm.omega[k] * lm.omega[k];
        EXPECT_NEAR(s.value(L), 1.0, 1e-12);
        EXPECT_NEAR(s.value(0), 0.0, 1e-12);
        EXPECT_NEAR(s.slope(0), 0.0, 1e-10 * s.beta);
        // Moment: EI phi''(L) = J_t w^2 phi'(L); shear: EI phi'''(L) = -M_t w^2 phi(L) (phi''' by differences).
        const double scale = EI * s.beta * s.beta * (1 + std::abs(s.slope(L)) / s.beta);
        EXPECT_NEAR(EI * s.curvature(L), p.shape_tip_inertia * w2 * s.slope(L), 1e-9 * scale);
        const double h = 1e-4 * L, d3 = (s.curvature(L - h) - 4 * s.curvature(L - h / 2) + 3 * s.curvature(L)) / h;
        EXPECT_NEAR(EI * d3, -p.shape_tip_mass * w2, 1e-5 * EI * std::pow(s.beta, 3) * (1 + rm));
        // The Rayleigh quotient of the mode is its frequency, and modes are orthogonal.
        EXPECT_NEAR(K(k, k) / M(k, k), w2, 1e-9 * w2);
        for (int l = 0; l < k; ++l) {
          EXPECT_NEAR(M(k, l), 0.0, 1e-9 * std::sqrt(M(k, k) * M(l, l))) << "l = " << l + 1;
          EXPECT_NEAR(K(k, l), 0.0, 1e-9 * std::sqrt(K(k, k) * K(l, l))) << "l = " << l + 1;
        }
      }
    }
}

TEST(ClampedMassModes, RejectNegativeBody) {
  ArmParams a;
  LinkParams p = link(1.0, 1.0, 1.0, 1);
  p.shape_tip_mass = -0.1;
  a.links.push_back(p);
  EXPECT_THROW(ArmModel{a}, std::invalid_argument);
}
