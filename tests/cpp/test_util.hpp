// Shared helpers for the C++ unit tests: reference arms, seeded random states, finite
// differences and matrix comparisons. Header-only; included by every tests/cpp/test_*.cpp.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <type_traits>

#include "flexdlcc/discretisation.hpp"
#include "flexdlcc/dynamics.hpp"
#include "flexdlcc/model.hpp"
#include "flexdlcc/simulation.hpp"

namespace flexdlcc_test {

using flexdlcc::ArmModel;
using flexdlcc::ArmParams;
using flexdlcc::DiscreteMap;
using flexdlcc::LinkParams;
using flexdlcc::Mat;
using flexdlcc::Payload;
using flexdlcc::Scheme;
using flexdlcc::Vec;
using flexdlcc::Vec2;

constexpr double kPi = 3.14159265358979323846;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

inline LinkParams link(double L, double mu, double EI, int modes, double hub_mass = 0,
                       double hub_inertia = 0, double damping = 0) {
  LinkParams p;
  p.length = L;
  p.mass_per_length = mu;
  p.EI = EI;
  p.modes = modes;
  p.hub_mass = hub_mass;
  p.hub_inertia = hub_inertia;
  p.damping_ratio = damping;
  return p;
}

// Two links, modes (2, 1), every kind of lumped mass, damping and an oblique gravity vector.
// Its fastest free-joint mode is a few hundred rad/s: a moderately stiff test arm.
inline ArmParams two_link_params(bool gravity = true, bool damping = true) {
  ArmParams a;
  a.links.push_back(link(0.8, 0.9, 40.0, 2, 0.5, 0.01, damping ? 0.02 : 0.0));
  a.links.push_back(link(0.6, 0.6, 20.0, 1, 0.3, 0.005, damping ? 0.01 : 0.0));
  a.tip_mass = 0.2;
  a.tip_inertia = 0.003;
  if (gravity) a.gravity = Vec2(0.7, -9.81);
  return a;
}

// Three links, modes (1, 0, 2): a rigid link in the middle exercises the coordinate indexing.
inline ArmParams three_link_params(bool gravity = true) {
  ArmParams a;
  a.links.push_back(link(0.5, 1.2, 30.0, 1, 0.0, 0.02, 0.01));
  a.links.push_back(link(0.4, 0.8, 25.0, 0, 0.4, 0.01, 0.0));
  a.links.push_back(link(0.45, 0.5, 15.0, 2, 0.25, 0.004, 0.03));
  a.tip_mass = 0.15;
  a.tip_inertia = 0.002;
  if (gravity) a.gravity = Vec2(-1.5, -9.0);
  return a;
}

// The paper's arm (docs/method.md §6): very light links, badly conditioned mass matrix, g = 0.
inline ArmParams paper_params() {
  ArmParams a;
  a.links.push_back(link(1.05, 4.05e-3, 2.0394, 1));
  a.links.push_back(link(1.05, 4.05e-3, 2.0394, 1));
  a.tip_mass = 0.1;
  return a;
}

// Random state: angles in [-pi, pi], deflections ~ defl_scale, rates ~ rate_scale.
inline DiscreteMap make_map(Scheme s, int n_sub, double Omega) {
  DiscreteMap m;
  m.scheme = s;
  m.n_sub = n_sub;
  m.Omega = Omega;
  return m;
}

inline Vec random_z(const ArmModel& m, std::mt19937& rng, double defl_scale) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vec z(m.n_coordinates());
  for (int i = 0; i < m.n_links(); ++i) z[i] = kPi * u(rng);
  for (int j = m.n_links(); j < m.n_coordinates(); ++j) z[j] = defl_scale * u(rng);
  return z;
}

inline Vec random_vec(int n, std::mt19937& rng, double scale) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vec v(n);
  for (int i = 0; i < n; ++i) v[i] = scale * u(rng);
  return v;
}

inline Vec random_state(const ArmModel& m, std::mt19937& rng, double defl_scale, double rate_scale) {
  Vec X(m.n_state());
  X.head(m.n_coordinates()) = random_z(m, rng, defl_scale);
  X.tail(m.n_coordinates()) = random_vec(m.n_coordinates(), rng, rate_scale);
  for (int j = m.n_links(); j < m.n_coordinates(); ++j) X[m.n_coordinates() + j] *= defl_scale * 10;
  return X;
}

// The one finite-difference stencil of the C++ tests: fourth-order central differences
// (points -2, -1, 1, 2; truncation error O(h^4)) of f: double -> double or -> Vec, at t.
template <class F>
auto fd_derivative(const F& f, double t, double h) {
  using R = std::decay_t<decltype(f(t))>;  // evaluated: no Eigen expression of temporaries
  const R f1 = f(t + h), f_1 = f(t - h), f2 = f(t + 2 * h), f_2 = f(t - 2 * h);
  return R((8 * (f1 - f_1) - (f2 - f_2)) / (12 * h));
}

// Second derivative of f: double -> double by the fourth-order five-point stencil.
template <class F>
double fd_second_derivative(const F& f, double t, double h) {
  return (-f(t + 2 * h) + 16 * f(t + h) - 30 * f(t) + 16 * f(t - h) - f(t - 2 * h)) / (12 * h * h);
}

// Directional derivative of a vector function: d/de f(x + e dir) at e = 0.
inline Vec fd_dir(const std::function<Vec(const Vec&)>& f, const Vec& x, const Vec& dir, double h) {
  return fd_derivative([&](double e) -> Vec { return f(x + e * dir); }, 0.0, h);
}

// Jacobian by fourth-order central differences, column j with step h[j].
inline Mat fd_jacobian(const std::function<Vec(const Vec&)>& f, const Vec& x, const Vec& steps) {
  Vec f0 = f(x);
  Mat J(f0.size(), x.size());
  for (int j = 0; j < x.size(); ++j) {
    Vec e = Vec::Zero(x.size());
    e[j] = 1;
    J.col(j) = fd_dir(f, x, e, steps[j]);
  }
  return J;
}

// Column-wise comparison: |A_j - B_j|_inf <= rtol * max(|B_j|_inf, floor) for every column,
// with floor = floor_frac * |B|_inf (so that a column that is ~0 is compared on the matrix's scale).
inline ::testing::AssertionResult columns_close(const Mat& A, const Mat& B, double rtol,
                                                double floor_frac = 1e-3) {
  if (A.rows() != B.rows() || A.cols() != B.cols())
    return ::testing::AssertionFailure() << "shape " << A.rows() << "x" << A.cols() << " vs "
                                         << B.rows() << "x" << B.cols();
  if (!A.allFinite() || !B.allFinite()) return ::testing::AssertionFailure() << "non-finite entries";
  const double scale = B.lpNorm<Eigen::Infinity>();
  for (int j = 0; j < A.cols(); ++j) {
    const double ref = std::max(B.col(j).lpNorm<Eigen::Infinity>(), floor_frac * scale);
    const double err = (A.col(j) - B.col(j)).lpNorm<Eigen::Infinity>();
    if (!(err <= rtol * ref)) {
      std::ostringstream s;
      s << "column " << j << ": error " << err << " > " << rtol << " * " << ref << "\nA col:\n"
        << A.col(j).transpose() << "\nB col:\n" << B.col(j).transpose();
      return ::testing::AssertionFailure() << s.str();
    }
  }
  return ::testing::AssertionSuccess();
}

// |a - b|_inf <= rtol * max(|b|_inf, abs_floor)
inline ::testing::AssertionResult vec_close(const Vec& a, const Vec& b, double rtol, double abs_floor = 0) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << "size " << a.size() << " vs " << b.size();
  if (!a.allFinite() || !b.allFinite()) return ::testing::AssertionFailure() << "non-finite entries";
  const double err = (a - b).lpNorm<Eigen::Infinity>();
  const double ref = std::max(b.lpNorm<Eigen::Infinity>(), abs_floor);
  if (err <= rtol * ref) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "error " << err << " > " << rtol << " * " << ref << "\n  a = "
                                       << a.transpose() << "\n  b = " << b.transpose();
}

// An ILP iterate on a reference arm for the LP tests: m intervals from a random start X(1)
// under random torques (n x m held, n x (m+1) linear), the states the nonlinear rollout, then
// (off_trajectory > 0) moved off it by that relative amount, as the LP's affine terms must
// handle an iterate whose states are not the map of each other; linearised there.
inline flexdlcc::Linearisation linearised_iterate(const ArmModel& model, const flexdlcc::DiscreteMap& map,
                                                  int m, unsigned seed, double off_trajectory = 0) {
  std::mt19937 rng(seed);
  const int n = model.n_links();
  const Vec X1 = random_state(model, rng, 0.01, 1.0);
  Mat T(n, map.linear_torque() ? m + 1 : m);
  for (int i = 0; i < T.cols(); ++i) T.col(i) = random_vec(n, rng, 0.5);
  const Payload pl{0.3, 0.004};
  Mat Xs = flexdlcc::rollout(model, map, X1, T, pl, m);
  for (int j = 1; j <= m; ++j)
    Xs.col(j).array() *= 1.0 + off_trajectory * random_vec(model.n_state(), rng, 1.0).array();
  return flexdlcc::linearise(model, map, Xs, T, pl, 1);
}

// Parameters [T(j) (, T(j+1)), m_p, I_p] of interval j under torques T (the order of Psi_p).
inline Vec interval_params(const flexdlcc::Linearisation& lin, const Mat& T, int j, double mp, double Ip) {
  const int n = lin.n, nT = lin.map.torque_params(n);
  Vec p(nT + 2);
  p.head(n) = T.col(j);
  if (nT == 2 * n) p.segment(n, n) = T.col(j + 1);
  p[nT] = mp;
  p[nT + 1] = Ip;
  return p;
}

// States 2n1 x (m+1) predicted by the linearised map from the given X(1) under (T, m_p, I_p):
// X(j+1) = F_j + Psi_x (X(j) - X^k(j)) + Psi_p (p_j - p_j^k).
inline Mat linearised_states(const flexdlcc::Linearisation& lin, const Mat& T, double mp, double Ip) {
  Mat X(lin.Xs.rows(), lin.m + 1);
  X.col(0) = lin.Xs.col(0);
  for (int j = 0; j < lin.m; ++j) {
    const Vec dp = interval_params(lin, T, j, mp, Ip) -
                   interval_params(lin, lin.T, j, lin.payload.mass, lin.payload.inertia);
    X.col(j + 1) = lin.F.col(j) + lin.psi_x(j) * (X.col(j) - lin.Xs.col(j)) + lin.psi_p(j) * dp;
  }
  return X;
}

}  // namespace flexdlcc_test
