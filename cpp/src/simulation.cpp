#include "flexdlcc/simulation.hpp"

#include <algorithm>
#include <limits>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace flexdlcc {

namespace {

// One adaptive integrator of X' = f(X, tau(t)) with tau affine in t on the current interval.
class Extrapolator {
 public:
  Extrapolator(const ArmModel& model, const Payload& pl, const SimulationOptions& opt)
      : model_(model), data_(model), pl_(pl), opt_(opt), K_(opt.extrapolation_stages) {
    const int ns = model.n_state();
    table_.assign(K_, Vec(ns));
    prev_.assign(K_, Vec(ns));
    f0_.resize(ns);
    tmp_.resize(ns);
    ym_.resize(ns);
    y_.resize(ns);
    tau_.resize(model.n_links());
  }

  // Advance X from t0 to t1 with tau(t) = ta + (t - t0)/(t1 - t0) (tb - ta) (tb = ta if held).
  void advance(Vec& X, double t0, double t1, const Vec& ta, const Vec& tb, double& H, long& steps,
               long& rejected, long& evals) {
    double t = t0;
    const double span = t1 - t0;
    auto torque_at = [&](double tt) {
      double lam = span > 0 ? (tt - t0) / span : 0;
      tau_ = ta + lam * (tb - ta);
    };
    const int n1 = model_.n_coordinates();
    auto f = [&](double tt, const Vec& x, Vec& out) {
      torque_at(tt);
      if (opt_.saturates()) {
        const auto qd = x.segment(n1, tau_.size());
        tau_ = tau_.cwiseMin(opt_.stall_torque - opt_.speed_slope.cwiseProduct(qd))
                   .cwiseMax(-opt_.stall_torque - opt_.speed_slope.cwiseProduct(qd));
      }
      state_derivative(model_, data_, x, tau_, pl_, out);
      ++evals;
    };
    while (t < t1) {
      if (steps + rejected > opt_.max_steps)
        throw std::runtime_error("simulate: more than max_steps steps; the motion is too stiff for rtol");
      if (opt_.interrupted && (steps + rejected) % SimulationOptions::kPollSteps == 0 && opt_.interrupted())
        throw SimulationInterrupted();
      double h = std::min(H, t1 - t);
      bool last = (t + h >= t1 - 1e-14 * std::max(1.0, std::abs(t1)));
      if (last) h = t1 - t;
      double err = std::numeric_limits<double>::infinity();
      try {
        err = attempt(t, h, X, f);
      } catch (const std::exception&) {
        // A trial step that leaves the model's domain (e.g. M not positive definite at a
        // wild intermediate state) is a rejected step, not a failure of the simulation.
      }
      if (!std::isfinite(err)) err = 1e10;
      double fac = 0.94 * std::pow(0.65 / std::max(err, 1e-12), 1.0 / (2 * K_ - 1));
      fac = std::min(4.0, std::max(0.2, fac));
      if (err <= 1.0) {
        X = table_[K_ - 1];
        t = last ? t1 : t + h;
        ++steps;
        if (!last || fac < 1) H = h * fac;  // do not let a short final step shrink H
      } else {
        ++rejected;
        H = h * fac;
        if (H < 1e-14 * std::max(1.0, std::abs(t)))
          throw std::runtime_error("simulate: step size underflow at t = " + std::to_string(t));
      }
    }
  }

  // One extrapolated step of size h from (t, X); the result is table_[K-1]. Returns the
  // scaled error estimate.
  template <class F>
  double attempt(double t, double h, const Vec& X, F& f) {
    f(t, X, f0_);
    // Modified midpoint with n_j = 2 (j+1) sub-steps; Aitken-Neville in (h/n_j)^2.
    for (int j = 0; j < K_; ++j) {
      const int nj = 2 * (j + 1);
      const double hs = h / nj;
      ym_ = X;
      y_ = X + hs * f0_;
      for (int i = 1; i < nj; ++i) {
        f(t + i * hs, y_, tmp_);
        Vec next = ym_ + 2 * hs * tmp_;
        ym_ = y_;
        y_ = next;
      }
      // Row j of the Aitken-Neville table from row j-1 (prev_).
      table_[0] = y_;
      for (int k = 1; k <= j; ++k) {
        const double r = double(nj) / (2 * (j - k + 1));
        table_[k] = table_[k - 1] + (table_[k - 1] - prev_[k - 1]) / (r * r - 1);
      }
      if (j + 1 < K_) std::swap(table_, prev_);
    }
    // table_[K-1] = T_{K,K} (order 2K), table_[K-2] = T_{K,K-1}: their gap estimates the error.
    const Vec& best = table_[K_ - 1];
    const Vec& second = table_[K_ - 2];
    double err = 0;
    for (Eigen::Index i = 0; i < X.size(); ++i) {
      const double sc = opt_.atol + opt_.rtol * std::max(std::abs(X[i]), std::abs(best[i]));
      err = std::max(err, std::abs(best[i] - second[i]) / sc);
    }
    return err;
  }

 private:
  const ArmModel& model_;
  DynamicsData data_;
  Payload pl_;
  SimulationOptions opt_;
  int K_;
  std::vector<Vec> table_, prev_;
  Vec f0_, tmp_, ym_, y_, tau_;
};

}  // namespace

SimulationResult simulate(const ArmModel& model, const CRefVec& X0, const CRefVec& t_nodes,
                          const Eigen::Ref<const Mat>& torques, bool linear, const Payload& pl,
                          const SimulationOptions& opt) {
  const int n = model.n_links(), ns = model.n_state();
  require_size(X0, ns, "X0");
  require_finite(X0, "X0");
  require_finite(t_nodes, "t");
  const int K = static_cast<int>(t_nodes.size()) - 1;
  if (K < 1) throw std::invalid_argument("t must have at least 2 time points");
  for (int j = 0; j < K; ++j)
    if (!(t_nodes[j + 1] > t_nodes[j]))
      throw std::invalid_argument("t must be strictly increasing (t[" + std::to_string(j + 1) + "] <= t[" + std::to_string(j) + "])");
  if (torques.rows() != n || torques.cols() != (linear ? K + 1 : K))
    throw std::invalid_argument("tau must be n x " + std::to_string(linear ? K + 1 : K) + " (" +
                                (linear ? "linear between time points" : "held on each interval") +
                                "), got " + std::to_string(torques.rows()) + " x " + std::to_string(torques.cols()));
  if (!torques.allFinite()) throw std::invalid_argument("tau must be finite");
  // The integrator treats an exception inside a trial step as a rejected step, so a bad
  // payload must be caught here (it would otherwise end as a step-size underflow).
  if (!(std::isfinite(pl.mass) && pl.mass >= 0))
    throw std::invalid_argument("payload_mass must be finite and >= 0, got " + std::to_string(pl.mass));
  if (!(std::isfinite(pl.inertia) && pl.inertia >= 0))
    throw std::invalid_argument("payload_inertia must be finite and >= 0, got " + std::to_string(pl.inertia));
  if (!(opt.rtol > 0 && opt.rtol < 1)) throw std::invalid_argument("rtol must be in (0, 1)");
  if (!(opt.atol > 0 && std::isfinite(opt.atol))) throw std::invalid_argument("atol must be finite and > 0");
  if (opt.extrapolation_stages < 2 || opt.extrapolation_stages > 12)
    throw std::invalid_argument("extrapolation_stages must be in [2, 12]");
  if (opt.samples_per_interval < 1) throw std::invalid_argument("samples_per_interval must be >= 1");
  if (opt.saturates()) {
    require_size(opt.stall_torque, n, "stall_torque");
    require_size(opt.speed_slope, n, "speed_slope");
    if (!(opt.stall_torque.array() > 0).all() || !opt.stall_torque.allFinite())
      throw std::invalid_argument("stall_torque must be finite and > 0 for every motor");
    if (!(opt.speed_slope.array() >= 0).all() || !opt.speed_slope.allFinite())
      throw std::invalid_argument("speed_slope must be finite and >= 0 for every motor");
  }

  const int S = opt.samples_per_interval;
  SimulationResult res;
  res.t.resize(K * S + 1);
  res.X.resize(ns, K * S + 1);
  Vec X = X0;
  res.t[0] = t_nodes[0];
  res.X.col(0) = X;
  Extrapolator ex(model, pl, opt);
  double H = (t_nodes[K] - t_nodes[0]) / K / 4;
  for (int j = 0; j < K; ++j) {
    const double t0 = t_nodes[j], t1 = t_nodes[j + 1];
    const Vec ta = torques.col(j), tb = linear ? Vec(torques.col(j + 1)) : ta;
    for (int s = 0; s < S; ++s) {
      const double a = t0 + (t1 - t0) * s / S, b = (s + 1 == S) ? t1 : t0 + (t1 - t0) * (s + 1) / S;
      // torque at sub-interval ends, from the interval's affine law
      const Vec tsa = ta + (tb - ta) * (double(s) / S), tsb = ta + (tb - ta) * (double(s + 1) / S);
      ex.advance(X, a, b, tsa, tsb, H, res.steps, res.rejected, res.evaluations);
      res.t[j * S + s + 1] = b;
      res.X.col(j * S + s + 1) = X;
    }
  }
  return res;
}

}  // namespace flexdlcc
