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

// Clamped-mass characteristic function at x = beta L. The tip's moment condition
// phi'' = (J_t beta^4 / mu) phi' and shear condition phi''' = -(M_t beta^4 / mu) phi, with
// phi = C - s S (C = cosh - cos, S = sinh - sin), each give s; equating them and multiplying
// by 2 e^{-x} (the O(1) parts cancel analytically, so the root keeps every digit at large x):
//   G = 2e + Ch cos x + b (Sh cos x - Ch sin x) - a (Sh cos x + Ch sin x) - a b (Ch cos x - 2e),
// e = e^{-x}, Ch = 1 + e^2 = 2e cosh x, Sh = 1 - e^2 = 2e sinh x, a = J_t beta^3 / mu =
// inertia_ratio x^3, b = M_t beta / mu = mass_ratio x. With a = b = 0 it is 2e (1 + cos x cosh x);
// with a = 0 the tip-mass equation 1 + cos cosh + b (cos sinh - sin cosh) = 0.
namespace {
double clamped_mass_characteristic(double x, double mass_ratio, double inertia_ratio) {
  const double e = std::exp(-x), ch = 1 + e * e, sh = 1 - e * e, co = std::cos(x), si = std::sin(x);
  const double a = inertia_ratio * x * x * x, b = mass_ratio * x;
  return 2 * e + ch * co + b * (sh * co - ch * si) - a * (sh * co + ch * si) - a * b * (ch * co - 2 * e);
}
}  // namespace

double clamped_mass_root(int k, double mass_ratio, double inertia_ratio) {
  if (k < 1) fail("mode index must be >= 1");
  if (!(std::isfinite(mass_ratio) && mass_ratio >= 0)) fail("mass_ratio must be finite and >= 0, got " + fmt(mass_ratio));
  if (!(std::isfinite(inertia_ratio) && inertia_ratio >= 0))
    fail("inertia_ratio must be finite and >= 0, got " + fmt(inertia_ratio));
  if (mass_ratio == 0 && inertia_ratio == 0) return clamped_free_root(k);
  // A tip body lowers every root below the clamped-free one (Rayleigh: more inertia, same
  // stiffness), one root per pi: scan for the k-th sign change in steps of pi / 64 up to the
  // k-th clamped-free root, then bisect to round-off.
  const double step = M_PI / 64, hi_end = clamped_free_root(k) + step;
  double x0 = 1e-9, f0 = clamped_mass_characteristic(x0, mass_ratio, inertia_ratio);
  int found = 0;
  for (int i = 1; i * step <= hi_end; ++i) {
    const double x1 = i * step, f1 = clamped_mass_characteristic(x1, mass_ratio, inertia_ratio);
    if ((f0 < 0) != (f1 < 0) && ++found == k) {
      double lo = x0, hi = x1, flo = f0;
      for (int it = 0; it < 200 && hi - lo > 1e-15 * hi; ++it) {
        const double mid = 0.5 * (lo + hi), fm = clamped_mass_characteristic(mid, mass_ratio, inertia_ratio);
        if ((fm < 0) == (flo < 0)) {
          lo = mid;
          flo = fm;
        } else {
          hi = mid;
        }
      }
      return 0.5 * (lo + hi);
    }
    x0 = x1;
    f0 = f1;
  }
  fail("clamped_mass_root: root " + std::to_string(k) + " not found below the clamped-free one (mass_ratio " +
       fmt(mass_ratio) + ", inertia_ratio " + fmt(inertia_ratio) + ")");
  return 0;  // not reached
}

// phi(x) = cosh bx - cos bx - s (sinh bx - sin bx), written in exponentials so that the
// large cosh/sinh terms cancel analytically (modes above the fourth lose all digits otherwise).
// cosh bx - s sinh bx = a e^{bx} + c e^{-bx}, a = (1-s)/2, c = (1+s)/2, and a e^{bx} =
// a_scaled e^{b(x-L)} with a_scaled = (1 - s) e^{bL} / 2: from the clamped-free condition
//   a_scaled = (sin bL - cos bL - e^{-bL}) / (1 - e^{-2bL} + 2 sin bL e^{-bL}),
// or with a tip body (mass ratio r, b = r bL) from the shear form of s, whose denominator is
// > 0 for every bL > 0 (the moment condition holds at the root):
//   a_scaled = (e + cos bL + sin bL - b (e + sin bL - cos bL)) / (1 + e^2 + 2 e cos bL + b (1 - e^2 - 2 e sin bL)).
ModeShape::ModeShape(double beta_, double L_, double mass_ratio, double inertia_ratio) : beta(beta_), L(L_) {
  const double bL = beta * L, e = std::exp(-bL);
  if (mass_ratio == 0 && inertia_ratio == 0) {
    const double denom = 1 - e * e + 2 * std::sin(bL) * e;  // 2 (sinh bL + sin bL) e^{-bL}
    s = ((1 + e * e) + 2 * std::cos(bL) * e) / denom;       // (cosh + cos)/(sinh + sin)
    a_scaled = (std::sin(bL) - std::cos(bL) - e) / denom;   // multiplies e^{b(x-L)}
  } else {
    const double b = mass_ratio * bL;
    const double denom = (1 + e * e + 2 * e * std::cos(bL)) + b * (1 - e * e - 2 * e * std::sin(bL));
    a_scaled = ((e + std::cos(bL) + std::sin(bL)) - b * (e + std::sin(bL) - std::cos(bL))) / denom;
    s = 1 - 2 * e * a_scaled;
  }
  c = (1 + s) / 2;
  const double raw_tip = a_scaled + c * e - std::cos(bL) + s * std::sin(bL);
  norm = 1.0 / raw_tip;
}

double ModeShape::value(double x) const {
  double bx = beta * x;
  return norm * (a_scaled * std::exp(beta * (x - L)) + c * std::exp(-bx) - std::cos(bx) + s * std::sin(bx));
}
double ModeShape::slope(double x) const {
  double bx = beta * x;
  return norm * beta * (a_scaled * std::exp(beta * (x - L)) - c * std::exp(-bx) + std::sin(bx) + s * std::cos(bx));
}
double ModeShape::curvature(double x) const {
  double bx = beta * x;
  return norm * beta * beta *
         (a_scaled * std::exp(beta * (x - L)) + c * std::exp(-bx) + std::cos(bx) - s * std::sin(bx));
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
    nonneg(p.shape_tip_mass, tag + "shape_tip_mass");
    nonneg(p.shape_tip_inertia, tag + "shape_tip_inertia");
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
    // Ratios of the shape's tip body to the link (0 without one, whatever the link's scale).
    const double mass_ratio = p.shape_tip_mass > 0 ? p.shape_tip_mass / lm.mass : 0.0;
    const double inertia_ratio = p.shape_tip_inertia > 0 ? p.shape_tip_inertia / (lm.mass * L * L) : 0.0;
    for (int k = 0; k < N; ++k) {
      double bL = 0;
      try {
        bL = clamped_mass_root(k + 1, mass_ratio, inertia_ratio);
      } catch (const std::invalid_argument& e) {
        fail(tag + "shape tip body out of range for the link: " + e.what());
      }
      lm.shapes.emplace_back(bL / L, L, mass_ratio, inertia_ratio);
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
    // Modal mass with the shape's tip body (phi(L) = 1): each mode of the clamped link and
    // body decays at the damping ratio (for clamped-free modes the link's own M_kk).
    for (int k = 0; k < N; ++k)
      lm.damping[k] = 2 * p.damping_ratio * lm.omega[k] *
                      (lm.Mphi(k, k) + p.shape_tip_mass + p.shape_tip_inertia * lm.tip_slope[k] * lm.tip_slope[k]);
    links_.push_back(std::move(lm));
  }
}

}  // namespace flexdlcc
