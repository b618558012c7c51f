#include "flexdlcc/lp_assembly.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace flexdlcc {

const char* row_group_name(RowGroup g) {
  switch (g) {
    case RowGroup::TorqueSpeed: return "torque_speed";
    case RowGroup::JointPosition: return "joint_position";
    case RowGroup::JointSpeed: return "joint_speed";
    case RowGroup::Deflection: return "deflection";
    case RowGroup::TipDeflection: return "tip_deflection";
    case RowGroup::FinalPosition: return "final_joint_position";
    case RowGroup::FinalVelocity: return "final_joint_velocity";
    case RowGroup::FinalDeflection: return "final_deflection";
    case RowGroup::FinalDeflectionRate: return "final_deflection_rate";
    case RowGroup::Path: return "path";
    case RowGroup::Dynamics: return "dynamics";
    case RowGroup::MoveLimit: return "move_limits";
    default: return "?";
  }
}

void LpSettings::validate(int n, int n1, int m) const {
  auto need = [](const Vec& v, Eigen::Index size, const char* name) {
    if (v.size() != size)
      throw std::invalid_argument(std::string(name) + " must have length " + std::to_string(size) +
                                  ", got " + std::to_string(v.size()));
  };
  if (torque_limits) {
    need(K1, n, "K1");
    need(K2, n, "K2");
  }
  need(q_lo, n, "q_lo");
  need(q_hi, n, "q_hi");
  need(qd_max, n, "qd_max");
  need(delta_max, n1 - n, "delta_max");
  need(X_final, 2 * n1, "X_final");
  need(final_tol, 2 * n1, "final_tol");
  if (final_weight.size() != 0) need(final_weight, 2 * n1, "final_weight");
  need(Delta_T, n, "Delta_T");
  if (Delta_jump.size() != 0) need(Delta_jump, n, "Delta_jump");
  if (step_cost.size() != 0) need(step_cost, n, "step_cost");
  if (!X_final.allFinite()) throw std::invalid_argument("X_final must be finite");
  auto no_nan = [](const auto& v, const char* name) {
    if (v.array().isNaN().any()) throw std::invalid_argument(std::string(name) + " must not hold NaN");
  };
  if (torque_limits && !((K1.array() >= 0).all() && K1.allFinite() && (K2.array() >= 0).all() && K2.allFinite()))
    throw std::invalid_argument("K1 and K2 must be finite and >= 0");
  no_nan(q_lo, "q_lo");
  no_nan(q_hi, "q_hi");
  if (!((qd_max.array() > 0).all())) throw std::invalid_argument("qd_max must be > 0 (+inf: none)");
  if (!((delta_max.array() > 0).all())) throw std::invalid_argument("delta_max must be > 0 (+inf: none)");
  if (!((Delta_jump.array() >= 0).all())) throw std::invalid_argument("Delta_jump must be >= 0 (+inf: off)");
  if (!((step_cost.array() >= 0).all() && step_cost.allFinite()))
    throw std::invalid_argument("step_cost must be finite and >= 0 (0: off)");
  if (!(w_I >= 0 && std::isfinite(w_I))) throw std::invalid_argument("w_I must be finite and >= 0");
  if (!q_path.allFinite()) throw std::invalid_argument("q_path must be finite");
  if (!((final_tol.array() >= 0).all()))
    throw std::invalid_argument("final_tol must be >= 0 (+inf: not imposed)");
  if (!((final_weight.array() > 0).all() && final_weight.allFinite()))
    throw std::invalid_argument("final_weight must be finite and > 0");
  if (!((slack_scale.array() > 0).all() && slack_scale.allFinite()))
    throw std::invalid_argument("slack_scale must be finite and > 0");
  if (!((Delta_T.array() > 0).all())) throw std::invalid_argument("Delta_T must be > 0");
  if (!(Delta_m > 0) || !(Delta_I > 0)) throw std::invalid_argument("Delta_m, Delta_I must be > 0");
  if (!(d_max > 0)) throw std::invalid_argument("d_max must be > 0");
  if (polygon_sides < 3) throw std::invalid_argument("polygon_sides must be >= 3");
  if (!(rho > 0 && std::isfinite(rho))) throw std::invalid_argument("rho must be finite and > 0");
  if (!(rho_elastic >= 0 && std::isfinite(rho_elastic)))
    throw std::invalid_argument("rho_elastic must be finite and >= 0 (0: rho)");
  if (!(payload_max >= 0)) throw std::invalid_argument("payload_max must be >= 0");
  if (q_path.size() > 0 && (q_path.rows() != n || q_path.cols() != m + 1))
    throw std::invalid_argument("q_path must be n x (m+1)");
  if (q_path.size() > 0 && !(eps_path > 0)) throw std::invalid_argument("eps_path must be > 0");
}

namespace {

using Triplet = Eigen::Triplet<double, int>;

// Collects rows "c . X(j) + sum direct <= / >= bounds" and expands the state part by the
// chosen form.
class RowBuilder {
 public:
  RowBuilder(const Linearisation& lin, const LpData& lp, LpForm form, const Transition* tr)
      : lin_(lin), lp_(lp), form_(form), tr_(tr), ns_(2 * lin.n1) {}

  // state: (index into X, coefficient) pairs at state column j (0 = the given X(1));
  // direct: (column, coefficient) pairs. In elastic mode a row of a path family becomes
  // lo <= a x + scale e_g and a x - scale e_g <= hi (two rows when both sides are finite).
  // curv: (index into the interval values G, coefficient) pairs of the row's nonlinear part
  // (LpData::curvature).
  void add(int j, const std::vector<std::pair<int, double>>& state,
           const std::vector<std::pair<int, double>>& direct, double lo, double hi, RowGroup g,
           const std::vector<std::pair<int, double>>* curv = nullptr) {
    const int gi = static_cast<int>(g);
    if (lp_.col_elastic < 0 || gi > static_cast<int>(RowGroup::Path) ||
        (gi >= static_cast<int>(RowGroup::FinalPosition) && g != RowGroup::Path)) {
      add_curvature(curv);
      add_row(j, state, direct, lo, hi, g, -1, 0);
      return;
    }
    const double scale = elastic_scale(g, lo, hi);
    const int col = lp_.col_elastic + (g == RowGroup::Path ? 5 : gi);
    if (std::isfinite(lo)) {
      add_curvature(curv);
      add_row(j, state, direct, lo, kInf, g, col, scale);
    }
    if (std::isfinite(hi)) {
      add_curvature(curv);
      add_row(j, state, direct, -kInf, hi, g, col, -scale);
    }
  }

  // Curvature entries of the next row.
  void add_curvature(const std::vector<std::pair<int, double>>* curv) {
    if (curv == nullptr) return;
    const int r = static_cast<int>(lower.size());
    for (auto& [i, c] : *curv) curvature.emplace_back(r, i, c);
  }

  double d_max = 1.0;  // scale of the tip-polygon rows

  std::vector<Triplet> trip, curvature;
  std::vector<double> lower, upper;
  std::vector<int> group;

 private:
  // Units of the ILP merit's violation measure per family.
  double elastic_scale(RowGroup g, double lo, double hi) const {
    switch (g) {
      case RowGroup::TorqueSpeed: return 0.5 * (hi - lo);  // K1
      case RowGroup::Deflection: return 1e-3;
      case RowGroup::TipDeflection: return d_max;
      default: return 1.0;  // rad, rad/s
    }
  }

  void add_row(int j, const std::vector<std::pair<int, double>>& state,
               const std::vector<std::pair<int, double>>& direct, double lo, double hi, RowGroup g,
               int slack_col, double slack_coef) {
    const int r = static_cast<int>(lower.size());
    if (slack_col >= 0) trip.emplace_back(r, slack_col, slack_coef);
    const double shift = expand_state(r, j, state, trip);
    for (auto& [col, c] : direct) trip.emplace_back(r, col, c);
    lower.push_back(lo - shift);
    upper.push_back(hi - shift);
    group.push_back(static_cast<int>(g));
  }

 public:
  // The state term c . X(j) of row r in the LP's columns, appended to out; returns its
  // constant part (the given X(1), or X0(j) of the condensed recursion).
  double expand_state(int r, int j, const std::vector<std::pair<int, double>>& state,
                      std::vector<Triplet>& out) const {
    double shift = 0;
    if (j == 0) {
      for (auto& [s, c] : state) shift += c * lin_.Xs(s, 0);
    } else if (form_ == LpForm::Sparse) {
      for (auto& [s, c] : state) out.emplace_back(r, lp_.col_X + ns_ * (j - 1) + s, c);
    } else {
      const Mat& a = tr_->alpha[j];
      double cg = 0, cgI = 0;
      for (auto& [s, c] : state) {
        shift += c * tr_->X0(s, j);
        cg += c * tr_->gamma_m(s, j);
        cgI += c * tr_->gamma_I(s, j);
      }
      if (cg != 0) out.emplace_back(r, lp_.col_mp, cg);
      if (cgI != 0) out.emplace_back(r, lp_.col_Ip, cgI);
      for (Eigen::Index col = 0; col < a.cols(); ++col) {
        double v = 0;
        for (auto& [s, c] : state) v += c * a(s, col);
        if (v != 0) out.emplace_back(r, lp_.col_T + static_cast<int>(col), v);
      }
    }
    return shift;
  }

 private:
  const Linearisation& lin_;
  const LpData& lp_;
  LpForm form_;
  const Transition* tr_;
  int ns_;
};

// The end-effector polygon linearised at z^k: n_s . (d(z^k) + Jd (z - z^k)) <= apothem for the P
// outward normals n_s of a regular polygon inscribed in the circle of radius d_max, written as
// G z <= hi (G: P x n1).
struct TipPolygon {
  Eigen::Matrix<double, 2, Eigen::Dynamic> normals;
  double apothem;
  Eigen::Matrix<double, 2, Eigen::Dynamic> Jd;
  TipPolygon(double d_max, int P, int n1) : normals(2, P), apothem(d_max * std::cos(M_PI / P)), Jd(2, n1) {
    for (int side = 0; side < P; ++side) {
      const double ang = 2 * M_PI * side / P;
      normals.col(side) << std::cos(ang), std::sin(ang);
    }
  }
  void linearise(const ArmModel& model, const Vec& zk, Mat& G, Vec& hi) {
    const Vec2 d = tip_deviation(model, zk, Jd);
    G = normals.transpose() * Jd;
    hi = (G * zk).array() + apothem - (normals.transpose() * d).array();
  }
};

}  // namespace

LpData assemble_lp(const ArmModel& model, const Linearisation& lin, const LpSettings& s,
                   const Transition* transition) {
  const int n = lin.n, n1 = lin.n1, ns = 2 * n1, m = lin.m;
  s.validate(n, n1, m);
  if (n != model.n_links() || n1 != model.n_coordinates())
    throw std::invalid_argument("linearisation does not belong to this arm");
  if (s.form == LpForm::Condensed && (transition == nullptr || transition->m != m))
    throw std::invalid_argument("the condensed form needs the transition recursion of this linearisation");
  if (!s.torque_limits && !std::isfinite(s.d_max) && !std::isfinite(s.payload_max))
    throw std::invalid_argument(
        "with torque limits off and no d_max the payload is unbounded: set d_max or payload_max");
  const bool linear = lin.map.linear_torque();
  const int K = linear ? m + 1 : m;

  LpData lp;
  lp.torque_nodes = K;
  lp.col_mp = 0;
  lp.col_Ip = 1;
  lp.col_T = 2;
  lp.col_zeta = 2 + n * K;
  lp.col_X = s.form == LpForm::Sparse ? lp.col_zeta + 4 : -1;
  lp.n_col = lp.col_zeta + 4 + (s.form == LpForm::Sparse ? ns * m : 0);
  if (s.elastic) {
    lp.col_elastic = lp.n_col;
    lp.n_col += kElasticColumns;
  }
  if (s.step_cost.size() == n && (s.step_cost.array() > 0).any()) {
    lp.col_step = lp.n_col;
    lp.n_col += n * K;
  }

  // Columns: bounds from the move limits, cost of "maximise m_p + w_I I_p - rho sum zeta".
  lp.cost = Vec::Zero(lp.n_col);
  lp.col_lower = Vec::Constant(lp.n_col, -kInf);
  lp.col_upper = Vec::Constant(lp.n_col, kInf);
  const double mk = lin.payload.mass, Ik = lin.payload.inertia;
  lp.cost[lp.col_mp] = -1.0;
  lp.col_lower[lp.col_mp] = std::max(0.0, mk - s.Delta_m);
  lp.col_upper[lp.col_mp] = std::min(s.payload_max, mk + s.Delta_m);
  if (lp.col_lower[lp.col_mp] > lp.col_upper[lp.col_mp]) lp.col_lower[lp.col_mp] = lp.col_upper[lp.col_mp];
  if (s.optimise_inertia) {
    lp.cost[lp.col_Ip] = -s.w_I;
    lp.col_lower[lp.col_Ip] = std::max(0.0, Ik - s.Delta_I);
    lp.col_upper[lp.col_Ip] = Ik + s.Delta_I;
  } else {
    lp.col_lower[lp.col_Ip] = lp.col_upper[lp.col_Ip] = Ik;
  }
  for (int i = 0; i < K; ++i)
    for (int a = 0; a < n; ++a) {
      const int c = lp.col_T + n * i + a;
      lp.col_lower[c] = lin.T(a, i) - s.Delta_T[a];
      lp.col_upper[c] = lin.T(a, i) + s.Delta_T[a];
    }
  for (int g = 0; g < 4; ++g) {
    lp.cost[lp.col_zeta + g] = s.rho;
    lp.col_lower[lp.col_zeta + g] = 0.0;
  }
  for (int c = lp.col_elastic; c >= 0 && c < lp.col_elastic + kElasticColumns; ++c) {
    lp.cost[c] = s.rho_elastic > 0 ? s.rho_elastic : s.rho;
    lp.col_lower[c] = 0.0;
  }
  for (int c = lp.col_step; c >= 0 && c < lp.col_step + n * K; ++c) {
    lp.cost[c] = s.step_cost[(c - lp.col_step) % n];
    lp.col_lower[c] = 0.0;
  }

  RowBuilder rows(lin, lp, s.form, transition);
  if (std::isfinite(s.d_max)) rows.d_max = s.d_max;
  using Terms = std::vector<std::pair<int, double>>;

  // Linearised dynamics (sparse form): X(j+1) - Psi_x X(j) - Psi_p p = Psi_j.
  const int n_values = ns + lin.sub_width() * lin.interior_substeps();  // G per interval
  if (s.form == LpForm::Sparse) {
    const Mat psi = affine_terms(lin);
    const int nT = lin.map.torque_params(n);
    for (int j = 0; j < m; ++j) {
      const auto Px = lin.psi_x(j);
      const auto Pp = lin.psi_p(j);
      Vec rhs = psi.col(j);
      if (j == 0) rhs += Px * lin.Xs.col(0);
      for (int r = 0; r < ns; ++r) {
        const int row = static_cast<int>(rows.lower.size());
        rows.trip.emplace_back(row, lp.col_X + ns * j + r, 1.0);
        rows.curvature.emplace_back(row, n_values * j + r, -1.0);  // the row is X(j+1) - F_j
        if (j > 0)
          for (int c = 0; c < ns; ++c)
            if (Px(r, c) != 0) rows.trip.emplace_back(row, lp.col_X + ns * (j - 1) + c, -Px(r, c));
        for (int a = 0; a < n; ++a) {
          if (Pp(r, a) != 0) rows.trip.emplace_back(row, lp.col_T + n * j + a, -Pp(r, a));
          if (nT == 2 * n && Pp(r, n + a) != 0)
            rows.trip.emplace_back(row, lp.col_T + n * (j + 1) + a, -Pp(r, n + a));
        }
        if (Pp(r, nT) != 0) rows.trip.emplace_back(row, lp.col_mp, -Pp(r, nT));
        if (Pp(r, nT + 1) != 0) rows.trip.emplace_back(row, lp.col_Ip, -Pp(r, nT + 1));
        rows.lower.push_back(rhs[r]);
        rows.upper.push_back(rhs[r]);
        rows.group.push_back(static_cast<int>(RowGroup::Dynamics));
      }
    }
  }

  // Motor torque-speed bounds with the LP's own joint speeds: -K1 <= T + K2 qdot <= K1.
  if (s.torque_limits)
    for (int i = 0; i < K; ++i)
      for (int a = 0; a < n; ++a) {
        const Terms direct{{lp.col_T + n * i + a, 1.0}};
        rows.add(i, {{n1 + a, s.K2[a]}}, direct, -s.K1[a], s.K1[a], RowGroup::TorqueSpeed);
        if (!linear && s.torque_bound_both_ends)
          rows.add(i + 1, {{n1 + a, s.K2[a]}}, direct, -s.K1[a], s.K1[a], RowGroup::TorqueSpeed);
      }

  // Smooth steps: bound the jumps of the step between consecutive torque nodes.
  if (s.Delta_jump.size() == n)
    for (int a = 0; a < n; ++a) {
      if (!std::isfinite(s.Delta_jump[a])) continue;
      for (int i = 0; i + 1 < K; ++i) {
        const double base = lin.T(a, i + 1) - lin.T(a, i);
        rows.add(0, {}, {{lp.col_T + n * (i + 1) + a, 1.0}, {lp.col_T + n * i + a, -1.0}},
                 base - s.Delta_jump[a], base + s.Delta_jump[a], RowGroup::MoveLimit);
      }
    }

  // Step magnitudes: s >= T - T^k and s >= T^k - T, so that the cost step_cost s is the l1
  // length of the torque step.
  if (lp.col_step >= 0)
    for (int i = 0; i < K; ++i)
      for (int a = 0; a < n; ++a) {
        const int c = lp.col_T + n * i + a, d = lp.col_step + n * i + a;
        rows.add(0, {}, {{c, 1.0}, {d, -1.0}}, -kInf, lin.T(a, i), RowGroup::MoveLimit);
        rows.add(0, {}, {{c, 1.0}, {d, 1.0}}, lin.T(a, i), kInf, RowGroup::MoveLimit);
      }

  // Motor bounds and the tip polygon at the interior sub-steps too, linearised:
  // x_s = x_s^k + Jx_s (X(j) - X^k(j)) + Jp_s (p - p^k), x = [z, thetadot].
  const int S = lin.interior_substeps();
  const bool sub_torque = s.torque_limits && s.torque_bound_substeps && S > 0;
  const bool sub_tip = std::isfinite(s.d_max) && n1 > n && s.tip_bound_substeps && S > 0;
  if (sub_torque || sub_tip) {
    const int nT = lin.map.torque_params(n), np = lin.np(), w = lin.sub_width();
    TipPolygon polygon(std::isfinite(s.d_max) ? s.d_max : 1.0, s.polygon_sides, n1);
    Mat G;
    Vec hi;
    // Buffers reused by every sub-step row (thousands per LP on a light arm).
    Eigen::RowVectorXd g(w), gx(ns), gp(np);
    Terms state, direct, curv;
    state.reserve(ns);
    direct.reserve(np + 2);
    curv.reserve(w);
    // Adds lo <= g . x_s + direct . T_applied <= hi for the row g over x_s (w values).
    auto add_substep_row = [&](int j, int q, const Vec& pk, const Terms& applied, double lo, double hi) {
      const auto Jx = lin.sub_Jx.block(w * q, ns * j, w, ns);
      const auto Jp = lin.sub_Jp.block(w * q, np * j, w, np);
      gx.noalias() = g * Jx;
      gp.noalias() = g * Jp;
      const double c0 = g.dot(lin.sub_x.col(j).segment(w * q, w)) - gx.dot(lin.Xs.col(j)) - gp.dot(pk);
      state.clear();
      direct.assign(applied.begin(), applied.end());
      for (int c = 0; c < ns; ++c)
        if (gx[c] != 0) state.emplace_back(c, gx[c]);
      for (int i = 0; i < nT; ++i)
        if (gp[i] != 0) direct.emplace_back(lp.col_T + n * (j + i / n) + i % n, gp[i]);
      if (gp[nT] != 0) direct.emplace_back(lp.col_mp, gp[nT]);
      if (gp[nT + 1] != 0) direct.emplace_back(lp.col_Ip, gp[nT + 1]);
      curv.clear();
      for (int i = 0; i < w; ++i)
        if (g[i] != 0) curv.emplace_back(n_values * j + ns + w * q + i, g[i]);
      rows.add(j, state, direct, lo - c0, hi - c0, lo > -kInf ? RowGroup::TorqueSpeed : RowGroup::TipDeflection,
               &curv);
    };
    Terms applied;
    applied.reserve(2);
    for (int j = 0; j < m; ++j) {
      Vec pk(np);
      pk.head(n) = lin.T.col(j);
      if (nT == 2 * n) pk.segment(n, n) = lin.T.col(j + 1);
      pk[nT] = lin.payload.mass;
      pk[nT + 1] = lin.payload.inertia;
      // At most s.substep_points interior points per interval, evenly spread.
      auto stride_for = [S](int points) { return std::max(1, (S + points - 1) / std::max(1, points)); };
      const int stride = stride_for(s.substep_points), tip_stride = stride_for(s.tip_substep_points);
      for (int q = 0; q < S; ++q) {
        const bool torque_here = sub_torque && (q + 1) % stride == 0;
        const bool tip_here = sub_tip && (q + 1) % tip_stride == 0;
        if (!torque_here && !tip_here) continue;
        const double lam = double(q + 1) / lin.map.n_sub;  // where the sub-step sits in the interval
        if (torque_here)
          for (int a = 0; a < n; ++a) {
            g.setZero();
            g[n1 + a] = s.K2[a];
            applied.assign(1, {lp.col_T + n * j + a, nT == 2 * n ? 1 - lam : 1.0});
            if (nT == 2 * n) applied.emplace_back(lp.col_T + n * (j + 1) + a, lam);
            add_substep_row(j, q, pk, applied, -s.K1[a], s.K1[a]);
          }
        if (tip_here) {
          polygon.linearise(model, lin.sub_x.col(j).segment(w * q, n1), G, hi);
          applied.clear();
          for (Eigen::Index side = 0; side < G.rows(); ++side) {
            g.setZero();
            g.head(n1) = G.row(side);  // with z = z_s
            add_substep_row(j, q, pk, applied, -kInf, hi[side]);
          }
        }
      }
    }
  }

  // State bounds along the motion, X(2..m+1).
  for (int j = 1; j <= m; ++j) {
    for (int a = 0; a < n; ++a) {
      if (std::isfinite(s.q_lo[a]) || std::isfinite(s.q_hi[a]))
        rows.add(j, {{a, 1.0}}, {}, s.q_lo[a], s.q_hi[a], RowGroup::JointPosition);
      if (std::isfinite(s.qd_max[a]))
        rows.add(j, {{n1 + a, 1.0}}, {}, -s.qd_max[a], s.qd_max[a], RowGroup::JointSpeed);
    }
    for (int k = 0; k < n1 - n; ++k)
      if (std::isfinite(s.delta_max[k]))
        rows.add(j, {{n + k, 1.0}}, {}, -s.delta_max[k], s.delta_max[k], RowGroup::Deflection);
    if (s.q_path.size() > 0)
      for (int a = 0; a < n; ++a)
        rows.add(j, {{a, 1.0}}, {}, s.q_path(a, j) - s.eps_path, s.q_path(a, j) + s.eps_path, RowGroup::Path);
  }

  // End-effector deflection polygon, linearised at the iterate:
  // n_s . (d(z^k) + Jd (z - z^k)) <= d_max cos(pi / P).
  if (std::isfinite(s.d_max) && n1 > n) {
    TipPolygon polygon(s.d_max, s.polygon_sides, n1);
    Mat G;
    Vec hi;
    for (int j = 1; j <= m; ++j) {
      polygon.linearise(model, lin.Xs.col(j).head(n1), G, hi);
      for (Eigen::Index side = 0; side < G.rows(); ++side) {
        Terms state;
        for (int q = 0; q < n1; ++q)
          if (G(side, q) != 0) state.emplace_back(q, G(side, q));
        rows.add(j, state, {}, -kInf, hi[side], RowGroup::TipDeflection);
      }
    }
  }

  // Final state with slacks: X_s - scale zeta <= X_f + tol, X_s + scale zeta >= X_f - tol.
  for (int q = 0; q < ns; ++q) {
    const bool vel = q >= n1;
    const bool modal = (vel ? q - n1 : q) >= n;
    const int g = modal ? (vel ? 3 : 2) : (vel ? 1 : 0);
    const RowGroup rg = static_cast<RowGroup>(static_cast<int>(RowGroup::FinalPosition) + g);
    const int zc = lp.col_zeta + g;
    const double sc = s.slack_scale[g];
    if (std::isinf(s.final_tol[q])) continue;  // not imposed (given path: the path fixes it)
    const double w = s.final_weight.size() ? s.final_weight[q] : 1.0;
    rows.add(m, {{q, w}}, {{zc, -sc}}, -kInf, w * s.X_final[q] + s.final_tol[q], rg);
    rows.add(m, {{q, w}}, {{zc, sc}}, w * s.X_final[q] - s.final_tol[q], kInf, rg);
  }

  // The LP's prediction of the final state X(m+1) = final_state_offset + final_state x.
  {
    std::vector<Triplet> trip;
    lp.final_state_offset.resize(ns);
    for (int q = 0; q < ns; ++q) lp.final_state_offset[q] = rows.expand_state(q, m, {{q, 1.0}}, trip);
    lp.final_state.resize(ns, lp.n_col);
    lp.final_state.setFromTriplets(trip.begin(), trip.end());
    lp.final_state.makeCompressed();
  }

  lp.n_row = static_cast<int>(rows.lower.size());
  lp.row_lower = Eigen::Map<Vec>(rows.lower.data(), lp.n_row);
  lp.row_upper = Eigen::Map<Vec>(rows.upper.data(), lp.n_row);
  lp.row_group = std::move(rows.group);
  lp.A.resize(lp.n_row, lp.n_col);
  lp.A.setFromTriplets(rows.trip.begin(), rows.trip.end());
  lp.A.makeCompressed();
  lp.curvature.resize(lp.n_row, n_values * m);
  lp.curvature.setFromTriplets(rows.curvature.begin(), rows.curvature.end());
  lp.curvature.makeCompressed();
  return lp;
}

}  // namespace flexdlcc
