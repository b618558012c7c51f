#include "flexdlcc/model.hpp"

#include <cmath>
#include <sstream>

namespace flexdlcc {

namespace {

void fail(const std::string& msg) { throw std::invalid_argument(msg); }

std::string fmt(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

// Legendre P_n(t) and P_n'(t) by the three-term recurrence.
void legendre(int n, double t, double& p, double& dp) {
  double p0 = 1, p1 = t;
  for (int k = 2; k <= n; ++k) {
    double p2 = ((2 * k - 1) * t * p1 - (k - 1) * p0) / k;
    p0 = p1;
    p1 = p2;
  }
  p = p1;
  dp = n * (t * p1 - p0) / (t * t - 1);
}

// Gauss-Legendre nodes/weights on [-1, 1] by Newton on P_n.
void gauss_legendre(int n, std::vector<double>& x, std::vector<double>& w) {
  x.resize(n);
  w.resize(n);
  for (int i = 0; i < n; ++i) {
    double t = std::cos(M_PI * (i + 0.75) / (n + 0.5)), p, dp;
    for (int it = 0; it < 100; ++it) {
      legendre(n, t, p, dp);
      double dt = p / dp;
      t -= dt;
      if (std::abs(dt) < 1e-16) break;
    }
    legendre(n, t, p, dp);
    x[i] = t;
    w[i] = 2 / ((1 - t * t) * dp * dp);
  }
}

}  // namespace

double clamped_free_root(int k) {
  static const double first[4] = {1.8751040687119611, 4.6940911329741746, 7.8547574382376126,
                                  10.995540734875467};
  if (k < 1) fail("mode index must be >= 1");
  double x = k <= 4 ? first[k - 1] : (2 * k - 1) * M_PI / 2;
  // Newton on 1 + cos x cosh x = 0, rewritten as cos x + 1/cosh x = 0 (well scaled).
  for (int it = 0; it < 50; ++it) {
    double g = std::cos(x) + 1 / std::cosh(x);
    double dg = -std::sin(x) - std::tanh(x) / std::cosh(x);
    double dx = g / dg;
    x -= dx;
    if (std::abs(dx) < 1e-15 * x) break;
  }
  return x;
}

// phi(x) = cosh bx - cos bx - s (sinh bx - sin bx), written in exponentials so that the
// large cosh/sinh terms cancel analytically (modes above the fourth lose all digits otherwise).
// cosh bx - s sinh bx = a e^{bx} + c e^{-bx}, a = (1-s)/2, c = (1+s)/2, and
// a e^{bx} = (sin bL - cos bL - e^{-bL}) e^{b(x-L)} / (1 - e^{-2bL} + 2 sin bL e^{-bL}).
namespace {
struct ShapeCoeffs {
  double s, a_scaled, c, norm;
};
ShapeCoeffs coeffs(double beta, double L) {
  double bL = beta * L, e = std::exp(-bL);
  double denom = 1 - e * e + 2 * std::sin(bL) * e;  // 2 (sinh bL + sin bL) e^{-bL}
  double s = ((1 + e * e) + 2 * std::cos(bL) * e) / denom;  // (cosh + cos)/(sinh + sin)
  double a_scaled = (std::sin(bL) - std::cos(bL) - e) / denom;  // multiplies e^{b(x-L)}
  double c = (1 + s) / 2;
  double raw_tip = a_scaled + c * e - std::cos(bL) + s * std::sin(bL);
  return {s, a_scaled, c, 1.0 / raw_tip};
}
}  // namespace

double ModeShape::value(double x) const {
  auto k = coeffs(beta, L);
  double bx = beta * x;
  return k.norm * (k.a_scaled * std::exp(beta * (x - L)) + k.c * std::exp(-bx) - std::cos(bx) +
                   k.s * std::sin(bx));
}
double ModeShape::slope(double x) const {
  auto k = coeffs(beta, L);
  double bx = beta * x;
  return k.norm * beta *
         (k.a_scaled * std::exp(beta * (x - L)) - k.c * std::exp(-bx) + std::sin(bx) +
          k.s * std::cos(bx));
}
double ModeShape::curvature(double x) const {
  auto k = coeffs(beta, L);
  double bx = beta * x;
  return k.norm * beta * beta *
         (k.a_scaled * std::exp(beta * (x - L)) + k.c * std::exp(-bx) + std::cos(bx) -
          k.s * std::sin(bx));
}

void require_size(const Eigen::Ref<const Vec>& v, Eigen::Index n, const char* name) {
  if (v.size() != n) {
    std::ostringstream s;
    s << name << " must have length " << n << ", got " << v.size();
    fail(s.str());
  }
}

void require_finite(const Eigen::Ref<const Vec>& v, const char* name) {
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i])) {
      std::ostringstream s;
      s << name << "[" << i << "] must be finite, got " << v[i];
      fail(s.str());
    }
}

void require_finite_scalar(double v, const char* name) {
  if (!std::isfinite(v)) fail(std::string(name) + " must be finite, got " + fmt(v));
}

ArmModel::ArmModel(const ArmParams& params) {
  if (params.links.empty()) fail("links: the arm needs at least one link");
  auto positive = [](double v, const std::string& name) {
    if (!(std::isfinite(v) && v > 0)) fail(name + " must be finite and > 0, got " + fmt(v));
  };
  auto nonneg = [](double v, const std::string& name) {
    if (!(std::isfinite(v) && v >= 0)) fail(name + " must be finite and >= 0, got " + fmt(v));
  };
  nonneg(params.tip_mass, "tip_mass");
  nonneg(params.tip_inertia, "tip_inertia");
  if (!params.gravity.allFinite()) fail("gravity must be finite");
  tip_mass_ = params.tip_mass;
  tip_inertia_ = params.tip_inertia;
  gravity_ = params.gravity;

  // 16 panels x 16 points: integrands are smooth exponentials/trig with at most
  // ~2*kMaxModesPerLink half-waves over the link, integrated to round-off.
  std::vector<double> gx, gw;
  gauss_legendre(16, gx, gw);
  const int panels = 16;

  n1_ = static_cast<int>(params.links.size());
  for (std::size_t i = 0; i < params.links.size(); ++i) {
    const LinkParams& p = params.links[i];
    std::string tag = "links[" + std::to_string(i) + "].";
    positive(p.length, tag + "length");
    positive(p.mass_per_length, tag + "mass_per_length");
    positive(p.EI, tag + "EI");
    nonneg(p.hub_mass, tag + "hub_mass");
    nonneg(p.hub_inertia, tag + "hub_inertia");
    nonneg(p.damping_ratio, tag + "damping_ratio");
    if (p.modes < 0 || p.modes > kMaxModesPerLink)
      fail(tag + "modes must be in [0, " + std::to_string(kMaxModesPerLink) + "], got " +
           std::to_string(p.modes));

    LinkModel lm;
    lm.p = p;
    lm.first_mode = n1_;
    n1_ += p.modes;
    const double L = p.length, mu = p.mass_per_length;
    const int N = p.modes;
    lm.mass = mu * L;
    lm.Sx = mu * L * L / 2;
    lm.Ixx = mu * L * L * L / 3;
    lm.S = Vec::Zero(N);
    lm.Sxk = Vec::Zero(N);
    lm.Mphi = Mat::Zero(N, N);
    lm.K = Mat::Zero(N, N);
    lm.tip_slope = Vec::Zero(N);
    lm.omega = Vec::Zero(N);
    lm.damping = Vec::Zero(N);
    for (int k = 0; k < N; ++k) {
      double bL = clamped_free_root(k + 1);
      lm.shapes.push_back(ModeShape{bL / L, L});
      lm.omega[k] = bL * bL * std::sqrt(p.EI / (mu * L * L * L * L));
      lm.tip_slope[k] = lm.shapes[k].slope(L);
    }
    Vec phi(N), ddphi(N);
    for (int pan = 0; pan < panels; ++pan) {
      double a = L * pan / panels, b = L * (pan + 1) / panels;
      for (std::size_t q = 0; q < gx.size(); ++q) {
        double x = 0.5 * (a + b) + 0.5 * (b - a) * gx[q];
        double w = 0.5 * (b - a) * gw[q];
        for (int k = 0; k < N; ++k) {
          phi[k] = lm.shapes[k].value(x);
          ddphi[k] = lm.shapes[k].curvature(x);
        }
        lm.S += w * mu * phi;
        lm.Sxk += w * mu * x * phi;
        lm.Mphi += w * mu * phi * phi.transpose();
        lm.K += w * p.EI * ddphi * ddphi.transpose();
      }
    }
    for (int k = 0; k < N; ++k) lm.damping[k] = 2 * p.damping_ratio * lm.omega[k] * lm.Mphi(k, k);
    links_.push_back(std::move(lm));
  }
}

}  // namespace flexdlcc
