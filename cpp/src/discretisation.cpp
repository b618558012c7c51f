#include "flexdlcc/discretisation.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <memory>
#include <stdexcept>
#include <vector>

#include "flexdlcc/parallel.hpp"

namespace flexdlcc {

Scheme scheme_from_string(const std::string& name) {
  if (name == "euler") return Scheme::Euler;
  if (name == "trapezoid") return Scheme::Trapezoid;
  if (name == "rk4") return Scheme::RK4;
  if (name == "gauss2") return Scheme::Gauss2;
  if (name == "radau3") return Scheme::Radau3;
  throw std::invalid_argument("scheme must be one of 'euler', 'trapezoid', 'rk4', 'gauss2', 'radau3', got '" + name +
                              "'");
}

std::string scheme_name(Scheme s) {
  switch (s) {
    case Scheme::Euler: return "euler";
    case Scheme::Trapezoid: return "trapezoid";
    case Scheme::RK4: return "rk4";
    case Scheme::Gauss2: return "gauss2";
    case Scheme::Radau3: return "radau3";
  }
  return "?";
}

bool is_collocation(Scheme s) { return s == Scheme::Gauss2 || s == Scheme::Radau3; }

const ButcherTableau& butcher_tableau(Scheme s) {
  // Hairer & Wanner, Solving ODEs II, tables IV.5.1 (Gauss, s = 2) and IV.5.6 (Radau IIA, s = 3).
  static const ButcherTableau gauss2 = [] {
    const double r = std::sqrt(3.0) / 6;
    ButcherTableau t;
    t.A.resize(2, 2);
    t.A << 0.25, 0.25 - r, 0.25 + r, 0.25;
    t.b.resize(2);
    t.b << 0.5, 0.5;
    t.c.resize(2);
    t.c << 0.5 - r, 0.5 + r;
    return t;
  }();
  static const ButcherTableau radau3 = [] {
    const double r = std::sqrt(6.0);
    ButcherTableau t;
    t.A.resize(3, 3);
    t.A << (88 - 7 * r) / 360, (296 - 169 * r) / 1800, (-2 + 3 * r) / 225,
           (296 + 169 * r) / 1800, (88 + 7 * r) / 360, (-2 - 3 * r) / 225,
           (16 - r) / 36, (16 + r) / 36, 1.0 / 9;
    t.b = t.A.row(2).transpose();  // stiffly accurate: Y+ is the last stage point
    t.c.resize(3);
    t.c << (4 - r) / 10, (4 + r) / 10, 1.0;
    return t;
  }();
  if (s == Scheme::Gauss2) return gauss2;
  if (s == Scheme::Radau3) return radau3;
  throw std::invalid_argument("scheme '" + scheme_name(s) + "' has no collocation tableau");
}

void DiscreteMap::validate() const {
  if (n_sub < 1) throw std::invalid_argument("n_sub must be >= 1, got " + std::to_string(n_sub));
  if (!(std::isfinite(Omega) && Omega > 0))
    throw std::invalid_argument("interval length Omega must be finite and > 0");
}

namespace {

// f and its Jacobians with respect to X and to the parameter vector p = [T-part, m_p, I_p],
// where the torque applied is tau = wa Ta + wb Tb (wb = 0 for held torque).
struct Eval {
  Vec f;
  Mat fX, fT, fp;
  Vec fm, fI;
  Vec tau;  // the torque applied
  int np;
  // The Jacobians' buffers are sized by the first evaluation that asks for them: a rollout
  // needs none.
  explicit Eval(int n1, int n, int np) : f(2 * n1), np(np), tau(n) {}
  void size_jacobians(int n1, int n) {
    if (fX.rows() == 2 * n1) return;
    fX.resize(2 * n1, 2 * n1);
    fT.resize(2 * n1, n);
    fp.resize(2 * n1, np);
    fm.resize(2 * n1);
    fI.resize(2 * n1);
  }
};

void eval(const ArmModel& model, DynamicsData& data, const Vec& X, const Vec& Ta, const Vec& Tb,
          double wa, double wb, bool linear, const Payload& pl, Eval& e, bool jac) {
  const int n = model.n_links();
  e.tau = wa * Ta;
  if (linear) e.tau += wb * Tb;
  const Vec& tau = e.tau;
  if (!jac) {
    state_derivative(model, data, X, tau, pl, e.f);
    return;
  }
  e.size_jacobians(model.n_coordinates(), n);
  state_derivative_jacobians(model, data, X, tau, pl, e.f, e.fX, e.fT, e.fm, e.fI);
  e.fp.leftCols(n) = wa * e.fT;
  int c = n;
  if (linear) {
    e.fp.middleCols(n, n) = wb * e.fT;
    c = 2 * n;
  }
  e.fp.col(c) = e.fm;
  e.fp.col(c + 1) = e.fI;
}

void check_finite_state(const Vec& X, const char* where) {
  if (!X.allFinite())
    throw std::runtime_error(std::string("non-finite state in ") + where +
                             ": the discrete map diverged (step too large for this arm?)");
}

// Torques of m intervals: n x m (held) or n x (m+1) (linear between nodes).
void check_torques(int n, const DiscreteMap& map, const Eigen::Ref<const Mat>& T, int m) {
  const int K = map.linear_torque() ? m + 1 : m;
  if (T.rows() != n || T.cols() != K)
    throw std::invalid_argument("torques must be n x " + std::to_string(K) + " (" +
                                (map.linear_torque() ? "m + 1 nodes, linear between" : "m held") + ", scheme " +
                                scheme_name(map.scheme) + "), got " + std::to_string(T.rows()) + " x " +
                                std::to_string(T.cols()));
}


// One sub-step Y -> Y+ of a collocation Runge-Kutta scheme (Butcher tableau A, b, c with s
// stages): the stage derivatives K = [K_1; ...; K_s] solve G(K) = K_i - f(Y + h sum_j a_ij K_j,
// tau_i) = 0 with tau_i the torque at the stage time c_i, and Y+ = Y + h sum_i b_i K_i.
// The buffers live here so that the sub-steps of an interval reuse them.
class CollocationStep {
 public:
  CollocationStep(const ButcherTableau& tab, int n1, int n, int np)
      : tab_(tab), s_(tab.stages()), ns_(2 * n1), stages_(s_, Eval(n1, n, np)), start_(n1, n, np) {
    K_.resize(s_ * ns_);
    G_.resize(s_ * ns_);
    M_.resize(s_ * ns_, s_ * ns_);
  }

  // wa(lam), wb(lam): weights of T(j), T(j+1) at the fraction lam of the interval; la, lb: the
  // sub-step's start and end fractions. With jac, Sx = dY+/dY and Sp = dY+/dp (implicit function
  // theorem at the converged stages).
  template <class Weights>
  void step(const ArmModel& model, DynamicsData& data, const DiscreteMap& map, double h, double la, double lb,
            Weights held, bool linear, const Vec& Ta, const Vec& Tb, const Payload& pl, Vec& Y, bool jac, Mat& Sx,
            Mat& Sp) {
    const int N = s_ * ns_;
    std::vector<double> lam(s_);
    for (int i = 0; i < s_; ++i) lam[i] = la + tab_.c[i] * (lb - la);
    auto eval_stages = [&](bool with_jac) {
      for (int i = 0; i < s_; ++i) {
        stage_point(Y, h, i);
        eval(model, data, Ys_, Ta, Tb, held(lam[i]), lam[i], linear, pl, stages_[i], with_jac);
      }
    };
    // Newton from K = 0 (every stage point at Y; an explicit predictor lands outside Newton's
    // basin on a stiff arm, as for the trapezoid), first with the simplified matrix
    // I - h A (x) fX(Y) at the sub-step start; refactored at the current stage points
    // (exact Newton) whenever the iteration contracts slowly.
    K_.setZero();
    eval(model, data, Y, Ta, Tb, held(lam[0]), lam[0], linear, pl, start_, true);
    factor([&](int) -> const Mat& { return start_.fX; }, h);
    bool exact = false, refactor = false, converged = false;
    double prev_step = std::numeric_limits<double>::infinity();
    const double scale = 1 + Y.lpNorm<Eigen::Infinity>();
    eval_stages(false);
    for (int it = 0; it < map.newton_max_iter; ++it) {
      if (refactor) {
        factor([&](int i) -> const Mat& { return stages_[i].fX; }, h);
        exact = true;
        refactor = false;
      }
      for (int i = 0; i < s_; ++i) G_.segment(ns_ * i, ns_) = K_.segment(ns_ * i, ns_) - stages_[i].f;
      dK_ = lu_.solve(G_);
      K_ -= dK_;
      if (!K_.allFinite()) break;
      const double step = h * dK_.lpNorm<Eigen::Infinity>();
      // Converged at newton_tol; or stalled at the round-off floor of f with an exact matrix
      // (the step no longer shrinks and is already below 1e-9), as the trapezoid does.
      if (step <= map.newton_tol * scale || (exact && step <= 1e-9 * scale && step >= 0.5 * prev_step)) {
        converged = true;
        break;
      }
      refactor = it > 0 && step > 0.25 * prev_step;
      exact = false;
      prev_step = step;
      eval_stages(refactor);
    }
    if (!converged)
    {
      char tol[32];
      std::snprintf(tol, sizeof tol, "%g", map.newton_tol);
      throw std::runtime_error(scheme_name(map.scheme) + ": Newton on the stage equations did not converge to " +
                               tol + " within " + std::to_string(map.newton_max_iter) +
                               " iterations (step too large for this arm?)");
    }
    Vec dY = Vec::Zero(ns_);
    for (int i = 0; i < s_; ++i) dY += tab_.b[i] * K_.segment(ns_ * i, ns_);
    if (jac) {
      // dG/dK = I - h diag(fX_i) (A (x) I), dG/dY = -[fX_i], dG/dp = -[fp_i]: so
      // dK/d[Y, p] = (dG/dK)^-1 [fX_i, fp_i], at the converged stage points.
      eval_stages(true);
      factor([&](int i) -> const Mat& { return stages_[i].fX; }, h);
      const int np = static_cast<int>(stages_[0].fp.cols());
      rhs_.resize(N, ns_ + np);
      for (int i = 0; i < s_; ++i) {
        rhs_.block(ns_ * i, 0, ns_, ns_) = stages_[i].fX;
        rhs_.block(ns_ * i, ns_, ns_, np) = stages_[i].fp;
      }
      dK_dq_ = lu_.solve(rhs_);
      Sx.setIdentity(ns_, ns_);
      Sp.setZero(ns_, np);
      for (int i = 0; i < s_; ++i) {
        Sx += (h * tab_.b[i]) * dK_dq_.block(ns_ * i, 0, ns_, ns_);
        Sp += (h * tab_.b[i]) * dK_dq_.block(ns_ * i, ns_, ns_, np);
      }
    }
    Y += h * dY;
  }

 private:
  // Ys_ = Y + h sum_j a_ij K_j.
  void stage_point(const Vec& Y, double h, int i) {
    Ys_ = Y;
    for (int j = 0; j < s_; ++j)
      if (tab_.A(i, j) != 0) Ys_ += (h * tab_.A(i, j)) * K_.segment(ns_ * j, ns_);
  }
  // LU of I - h [a_ij fX_i] (block row i scaled by stage i's Jacobian).
  template <class StageJacobian>
  void factor(StageJacobian fX, double h) {
    for (int i = 0; i < s_; ++i) {
      const Mat& Ji = fX(i);
      for (int j = 0; j < s_; ++j) M_.block(ns_ * i, ns_ * j, ns_, ns_) = (-h * tab_.A(i, j)) * Ji;
    }
    M_.diagonal().array() += 1.0;
    lu_.compute(M_);
  }

  const ButcherTableau& tab_;
  const int s_, ns_;
  std::vector<Eval> stages_;
  Eval start_;
  Vec K_, G_, dK_, Ys_;
  Mat M_, rhs_, dK_dq_;
  Eigen::PartialPivLU<Mat> lu_;
};
}  // namespace

void interval_map(const ArmModel& model, DynamicsData& data, const DiscreteMap& map,
                  const CRefVec& X, const CRefVec& Ta, const CRefVec& Tb, const Payload& pl,
                  RefVec Xnext, IntervalJacobian* J) {
  map.validate();
  const int n1 = model.n_coordinates(), n = model.n_links(), ns = 2 * n1;
  const bool linear = map.linear_torque();
  const int np = map.torque_params(n) + 2;
  require_size(X, ns, "X");
  require_size(Ta, n, "T(j)");
  require_finite(Ta, "T(j)");
  if (linear) {
    require_size(Tb, n, "T(j+1)");
    require_finite(Tb, "T(j+1)");
  }
  require_size(Xnext, ns, "Xnext");
  const double h = map.Omega / map.n_sub;
  const bool record = J != nullptr;  // the sub-step values
  const bool jac = record && !J->values_only;
  Vec Y = X;
  Vec TaV = Ta, TbV = linear ? Vec(Tb) : Vec(Vec::Zero(n));
  Mat Jx, Jp, Sx, Sp;
  if (jac) {
    Jx = Mat::Identity(ns, ns);
    Jp = Mat::Zero(ns, np);
    Sx.resize(ns, ns);
    Sp.resize(ns, np);
    J->sub_Jx.resize((n1 + n) * (map.n_sub - 1), ns);
    J->sub_Jp.resize((n1 + n) * (map.n_sub - 1), np);
  }
  if (record) J->sub_x.resize(n1 + n, map.n_sub - 1);
  Eval e1(n1, n, np), e2(n1, n, np), e3(n1, n, np), e4(n1, n, np);
  std::unique_ptr<CollocationStep> collocation;
  if (is_collocation(map.scheme)) collocation = std::make_unique<CollocationStep>(butcher_tableau(map.scheme), n1, n, np);
  const Mat I = Mat::Identity(ns, ns);
  // RK4's stages and the chain rule through them, allocated by their first assignment (once an
  // interval, and the chain rule's only with Jacobians); the products are small (2 n1 <= a few
  // tens): coefficient-based (lazyProduct), not blocked GEMM.
  Vec Y2, Y3, Y4;
  Mat kx, kp, sum_x, sum_p, stage, stage_p, chain;

  // The weight of T(j) at the fraction lam of the interval (1 for held torque; T(j+1) has lam).
  auto held = [linear](double lam) { return linear ? 1 - lam : 1.0; };
  for (int sub = 0; sub < map.n_sub; ++sub) {
    // Weights of T(j), T(j+1) at the start and end of this sub-step.
    const double la = double(sub) / map.n_sub, lb = double(sub + 1) / map.n_sub;
    switch (map.scheme) {
      case Scheme::Euler: {
        eval(model, data, Y, TaV, TbV, held(la), la, linear, pl, e1, jac);
        if (jac) {
          Sx = I + h * e1.fX;
          Sp = h * e1.fp;
        }
        Y += h * e1.f;
        break;
      }
      case Scheme::RK4: {
        // Stages at the start, middle (twice) and end of the sub-step.
        const double lm = 0.5 * (la + lb);
        eval(model, data, Y, TaV, TbV, held(la), la, linear, pl, e1, jac);
        Y2 = Y + 0.5 * h * e1.f;
        eval(model, data, Y2, TaV, TbV, held(lm), lm, linear, pl, e2, jac);
        Y3 = Y + 0.5 * h * e2.f;
        eval(model, data, Y3, TaV, TbV, held(lm), lm, linear, pl, e3, jac);
        Y4 = Y + h * e3.f;
        eval(model, data, Y4, TaV, TbV, held(lb), lb, linear, pl, e4, jac);
        if (jac) {
          // Chain rule through the stages: dk_i = fX(Y_i) dY_i + fp(Y_i), dY_i = I + c_i h dk_(i-1)
          // (c = 1/2, 1/2, 1); sum_x, sum_p accumulate k1 + 2 k2 + 2 k3 + k4.
          kx = e1.fX;
          kp = e1.fp;
          sum_x = kx;
          sum_p = kp;
          const Eval* next_stage[3] = {&e2, &e3, &e4};
          const double c[3] = {0.5 * h, 0.5 * h, h}, w[3] = {2, 2, 1};
          for (int i = 0; i < 3; ++i) {
            const Eval& e = *next_stage[i];
            stage = c[i] * kx;
            stage.diagonal().array() += 1.0;
            stage_p = c[i] * kp;
            kx = e.fX.lazyProduct(stage);
            chain = e.fX.lazyProduct(stage_p);
            kp = chain + e.fp;
            sum_x += w[i] * kx;
            sum_p += w[i] * kp;
          }
          Sx = (h / 6) * sum_x;
          Sx.diagonal().array() += 1.0;
          Sp = (h / 6) * sum_p;
        }
        Y += (h / 6) * (e1.f + 2 * e2.f + 2 * e3.f + e4.f);
        break;
      }
      case Scheme::Trapezoid: {
        // Y+ = Y + h/2 (f(Y, tau_a) + f(Y+, tau_b)), Newton from Y itself: on a stiff arm an
        // explicit predictor lands far outside Newton's basin (h w ~ 10 on the paper's arm).
        eval(model, data, Y, TaV, TbV, 1 - la, la, true, pl, e1, jac);
        Vec Yn = Y;
        bool converged = false;
        double prev_step = std::numeric_limits<double>::infinity();
        for (int it = 0; it < map.newton_max_iter; ++it) {
          eval(model, data, Yn, TaV, TbV, 1 - lb, lb, true, pl, e2, true);
          Vec G = Yn - Y - 0.5 * h * (e1.f + e2.f);
          Eigen::PartialPivLU<Mat> lu(I - 0.5 * h * e2.fX);
          Vec dY = lu.solve(G);
          Yn -= dY;
          if (!Yn.allFinite()) break;
          const double step = dY.lpNorm<Eigen::Infinity>(), scale = 1 + Yn.lpNorm<Eigen::Infinity>();
          // Converged at 1e-12; or stalled at the round-off floor of f (which grows with
          // cond(M)): the Newton step no longer shrinks and is already below 1e-9.
          if (step <= map.newton_tol * scale || (step <= 1e-9 * scale && step >= 0.5 * prev_step)) {
            converged = true;
            break;
          }
          prev_step = step;
        }
        if (!converged)
          throw std::runtime_error("trapezoid: Newton did not converge to 1e-12 within " +
                                   std::to_string(map.newton_max_iter) +
                                   " iterations (step too large for this arm?)");
        eval(model, data, Yn, TaV, TbV, 1 - lb, lb, true, pl, e2, true);
        if (jac) {
          Eigen::PartialPivLU<Mat> lu(I - 0.5 * h * e2.fX);
          Sx = lu.solve(I + 0.5 * h * e1.fX);
          Sp = lu.solve(0.5 * h * (e1.fp + e2.fp));
        }
        Y = Yn;
        break;
      }
      case Scheme::Gauss2:
      case Scheme::Radau3:
        collocation->step(model, data, map, h, la, lb, held, linear, TaV, TbV, pl, Y, jac, Sx, Sp);
        break;
    }
    check_finite_state(Y, "interval_map");
    const int w = n1 + n;
    if (record && sub + 1 < map.n_sub) J->sub_x.col(sub) = Y.head(w);
    if (jac) {
      chain = Sx.lazyProduct(Jp);
      Jp = chain + Sp;
      stage = Sx.lazyProduct(Jx);
      Jx.swap(stage);
      if (sub + 1 < map.n_sub) {
        J->sub_Jx.middleRows(w * sub, w) = Jx.topRows(w);
        J->sub_Jp.middleRows(w * sub, w) = Jp.topRows(w);
      }
    }
  }
  Xnext = Y;
  if (jac) {
    J->Px = std::move(Jx);
    J->Pp = std::move(Jp);
  }
}

namespace {

// The rollout from X1 under T over m intervals into Xs (2n1 x (m+1)); with `values`, also each
// interval's F_j and interior sub-step values into it (sized by sized_linearisation).
void roll(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1, const Eigen::Ref<const Mat>& T,
          const Payload& pl, int m, Mat& Xs, Linearisation* values) {
  const int n = model.n_links(), ns = model.n_state();
  const bool linear = map.linear_torque();
  if (m < 1) throw std::invalid_argument("number of intervals m must be >= 1");
  check_torques(n, map, T, m);
  require_size(X1, ns, "X1");
  require_finite(X1, "X1");
  DynamicsData data(model);
  IntervalJacobian J;
  J.values_only = true;
  const int ni = values != nullptr ? static_cast<int>(values->sub_x.rows()) : 0;
  Xs.resize(ns, m + 1);
  Xs.col(0) = X1;
  Vec next(ns);
  for (int j = 0; j < m; ++j) {
    interval_map(model, data, map, Xs.col(j), T.col(j), linear ? Vec(T.col(j + 1)) : Vec(T.col(j)), pl, next,
                 values != nullptr ? &J : nullptr);
    Xs.col(j + 1) = next;
    if (values == nullptr) continue;
    values->F.col(j) = next;
    if (ni > 0) values->sub_x.col(j) = Eigen::Map<const Vec>(J.sub_x.data(), ni);
  }
}

}  // namespace

Mat rollout(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1,
            const Eigen::Ref<const Mat>& T, const Payload& pl, int m) {
  Mat Xs;
  roll(model, map, X1, T, pl, m, Xs, nullptr);
  return Xs;
}

PathTracking track_joint_path(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1,
                              const Eigen::Ref<const Mat>& q_path, const Eigen::Ref<const Mat>& T_guess,
                              const Payload& pl, double tol, int max_iter) {
  map.validate();
  const int n = model.n_links(), ns = model.n_state();
  const bool linear = map.linear_torque();
  const int m = static_cast<int>(q_path.cols()) - 1;
  if (q_path.rows() != n || m < 1) throw std::invalid_argument("q_path must be n x (m+1) with m >= 1");
  check_torques(n, map, T_guess, m);
  require_size(X1, ns, "X1");
  require_finite(X1, "X1");
  if (!q_path.allFinite()) throw std::invalid_argument("q_path must be finite");
  if (!T_guess.allFinite()) throw std::invalid_argument("T_guess must be finite");
  PathTracking out;
  out.T = T_guess;
  out.Xs.resize(ns, m + 1);
  out.Xs.col(0) = X1;
  DynamicsData data(model);
  IntervalJacobian J;
  Vec next(ns), trial(ns);
  const int c0 = linear ? n : 0;  // columns of Pp for the torque being solved for
  for (int j = 0; j < m; ++j) {
    const Vec X = out.Xs.col(j);
    auto map_at = [&](const Vec& Tj, Vec& Xn, IntervalJacobian* Jp) {
      const Vec Ta = linear ? Vec(out.T.col(j)) : Tj;
      interval_map(model, data, map, X, Ta, Tj, pl, Xn, Jp);
    };
    Vec Tj = out.T.col(linear ? j + 1 : j);
    bool ok = out.failed_interval < 0;
    if (ok) {
      try {
        map_at(Tj, next, &J);
        Vec r = next.head(n) - q_path.col(j + 1);
        int it = 0;
        while (r.cwiseAbs().maxCoeff() > tol) {
          if (++it > max_iter) { ok = false; break; }
          const Mat D = J.Pp.block(0, c0, n, n);
          Eigen::PartialPivLU<Mat> lu(D);
          Vec step = lu.solve(r);
          if (!step.allFinite() || std::abs(lu.determinant()) < 1e-300) { ok = false; break; }
          // Halve the step while it does not reduce the residual (a far guess).
          double s = 1.0;
          const double r0 = r.norm();
          for (int h = 0; h < 30; ++h, s *= 0.5) {
            try {
              map_at(Tj - s * step, trial, nullptr);
            } catch (const std::exception&) {
              continue;  // the step left the model's domain: shorter
            }
            if (trial.allFinite() && (trial.head(n) - q_path.col(j + 1)).norm() < r0) break;
          }
          Tj -= s * step;
          map_at(Tj, next, &J);
          const Vec r_new = next.head(n) - q_path.col(j + 1);
          if (!r_new.allFinite() || r_new.norm() >= r0) { ok = false; break; }
          r = r_new;
        }
      } catch (const std::exception&) {
        ok = false;
      }
      if (ok) {
        out.T.col(linear ? j + 1 : j) = Tj;
        out.max_residual = std::max(out.max_residual, (next.head(n) - q_path.col(j + 1)).cwiseAbs().maxCoeff());
      } else {
        out.failed_interval = j;
      }
    }
    if (!ok) {  // the guess from here on
      map_at(Vec(out.T.col(linear ? j + 1 : j)), next, nullptr);
    }
    out.Xs.col(j + 1) = next;
  }
  return out;
}

namespace {

// A Linearisation of m intervals of `map` about torques T and payload pl: its header, and its
// matrices sized but not set (the iterate's states Xs neither).
Linearisation sized_linearisation(const ArmModel& model, const DiscreteMap& map, const Eigen::Ref<const Mat>& T,
                                  const Payload& pl, int m) {
  Linearisation lin;
  lin.m = m;
  lin.n = model.n_links();
  lin.n1 = model.n_coordinates();
  lin.map = map;
  lin.T = T;
  lin.payload = pl;
  const int ns = 2 * lin.n1, np = lin.np(), ni = lin.sub_width() * lin.interior_substeps();
  lin.Psi_x.resize(ns, ns * m);
  lin.Psi_p.resize(ns, np * m);
  lin.F.resize(ns, m);
  lin.sub_x.resize(ni, m);
  lin.sub_Jx.resize(ni, ns * m);
  lin.sub_Jp.resize(ni, np * m);
  return lin;
}

}  // namespace

Linearisation linearise(const ArmModel& model, const DiscreteMap& map,
                        const Eigen::Ref<const Mat>& Xs, const Eigen::Ref<const Mat>& T,
                        const Payload& pl, int threads) {
  map.validate();
  const int n = model.n_links(), n1 = model.n_coordinates(), ns = 2 * n1;
  const bool linear = map.linear_torque();
  const int m = static_cast<int>(Xs.cols()) - 1;
  if (Xs.rows() != ns || m < 1)
    throw std::invalid_argument("states must be 2n1 x (m+1) with m >= 1");
  check_torques(n, map, T, m);
  if (!Xs.allFinite()) throw std::invalid_argument("states must be finite");
  if (!T.allFinite()) throw std::invalid_argument("torques must be finite");
  Linearisation lin = sized_linearisation(model, map, T, pl, m);
  lin.Xs = Xs;
  const int np = lin.np(), ni = static_cast<int>(lin.sub_x.rows());

  parallel_ranges(m, threads, 8, [&](int begin, int end) {
    DynamicsData data(model);
    IntervalJacobian J;
    Vec next(ns);
    for (int j = begin; j < end; ++j) {
      interval_map(model, data, map, Xs.col(j), T.col(j), linear ? Vec(T.col(j + 1)) : Vec(T.col(j)),
                   pl, next, &J);
      lin.F.col(j) = next;
      lin.Psi_x.block(0, ns * j, ns, ns) = J.Px;
      lin.Psi_p.block(0, np * j, ns, np) = J.Pp;
      if (ni > 0) {
        lin.sub_x.col(j) = Eigen::Map<const Vec>(J.sub_x.data(), ni);
        lin.sub_Jx.block(0, ns * j, ni, ns) = J.sub_Jx;
        lin.sub_Jp.block(0, np * j, ni, np) = J.sub_Jp;
      }
    }
  });
  return lin;
}

Linearisation rollout_values(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1,
                             const Eigen::Ref<const Mat>& T, const Payload& pl, int m) {
  map.validate();
  if (m < 1) throw std::invalid_argument("number of intervals m must be >= 1");  // before sizing by m
  Linearisation lin = sized_linearisation(model, map, T, pl, m);
  lin.has_jacobians = false;
  lin.Psi_x.setZero();
  lin.Psi_p.setZero();
  lin.sub_Jx.setZero();
  lin.sub_Jp.setZero();
  roll(model, map, X1, T, pl, m, lin.Xs, &lin);
  return lin;
}

Shooting shoot(const ArmModel& model, const DiscreteMap& map, const Eigen::Ref<const Mat>& Xs,
               const Eigen::Ref<const Mat>& T, const Payload& pl, int threads) {
  map.validate();
  const int n = model.n_links(), n1 = model.n_coordinates(), ns = 2 * n1, w = n1 + n;
  const bool linear = map.linear_torque();
  const int m = static_cast<int>(Xs.cols()) - 1;
  if (Xs.rows() != ns || m < 1) throw std::invalid_argument("states must be 2n1 x (m+1) with m >= 1");
  check_torques(n, map, T, m);
  if (!Xs.allFinite()) throw std::invalid_argument("states must be finite");
  if (!T.allFinite()) throw std::invalid_argument("torques must be finite");
  const int S = map.n_sub - 1;
  Shooting out;
  out.F.resize(ns, m);
  out.sub_x.resize(w * S, m);
  DiscreteMap step = map;  // one sub-step of the interval map
  step.n_sub = 1;
  step.Omega = map.Omega / map.n_sub;
  parallel_ranges(m, threads, 8, [&](int begin, int end) {
    DynamicsData data(model);
    Vec Y(ns), next(ns);
    for (int j = begin; j < end; ++j) {
      Y = Xs.col(j);
      const Vec Ta = T.col(j), Tb = linear ? Vec(T.col(j + 1)) : Ta;
      for (int sub = 0; sub < map.n_sub; ++sub) {
        const double la = double(sub) / map.n_sub, lb = double(sub + 1) / map.n_sub;
        const Vec Tsa = linear ? Vec((1 - la) * Ta + la * Tb) : Ta;
        const Vec Tsb = linear ? Vec((1 - lb) * Ta + lb * Tb) : Ta;
        interval_map(model, data, step, Y, Tsa, Tsb, pl, next, nullptr);
        Y = next;
        if (sub < S) out.sub_x.block(w * sub, j, w, 1) = Y.head(w);
      }
      out.F.col(j) = Y;
    }
  });
  return out;
}

double max_natural_frequency(const ArmModel& model, const CRefVec& z, const Payload& pl) {
  const int n1 = model.n_coordinates();
  Mat M(n1, n1), K(n1, n1);
  mass_matrix(model, z, pl, M);
  static_stiffness(model, z, pl, K);
  Mat Ks = 0.5 * (K + K.transpose());
  Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(Ks, M, Eigen::EigenvaluesOnly);
  if (es.info() != Eigen::Success) throw std::runtime_error("eigen solver failed");
  // Largest |lambda|: an unstable equilibrium (an arm falling under gravity) has negative
  // eigenvalues whose sqrt(|lambda|) is the growth rate the step must resolve as well.
  return std::sqrt(es.eigenvalues().cwiseAbs().maxCoeff());
}

}  // namespace flexdlcc
