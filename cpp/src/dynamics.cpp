#include "flexdlcc/dynamics.hpp"

#include <unsupported/Eigen/AutoDiff>
#include <cmath>
#include <stdexcept>
#include <string>

namespace flexdlcc {

namespace {

template <class S>
using VecT = Eigen::Matrix<S, Eigen::Dynamic, 1>;
template <class S>
using Vec2T = Eigen::Matrix<S, 2, 1>;

// Derivative storage on the stack up to 64 directions (2 n1 + 2 <= 64: n1 <= 31), heap beyond.
using ADSmall = Eigen::AutoDiffScalar<Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 64, 1>>;
using ADLarge = Eigen::AutoDiffScalar<Eigen::VectorXd>;

using std::cos;
using std::sin;

// R(A) v and R(A)^T v from c = cos A, s = sin A.
template <class S>
inline Vec2T<S> rot(const S& c, const S& s, const S& x, const S& y) {
  return Vec2T<S>(c * x - s * y, s * x + c * y);
}
template <class S>
inline Vec2T<S> rotT(const S& c, const S& s, const Vec2T<S>& v) {
  return Vec2T<S>(c * v[0] + s * v[1], c * v[1] - s * v[0]);
}

// Inverse dynamics by the virtual-power (Kane) form of Lagrange's equations: every mass
// element's d'Alembert force projected on dr/dz. The spatial integrals of the mode shapes
// are the link constants of LinkModel; gravity enters as a base acceleration -g.
// `zero` is a zero of S with the right derivative size (AutoDiff).
template <class S>
void inverse_dynamics_t(const ArmModel& model, const VecT<S>& z, const VecT<S>& zd,
                        const VecT<S>& zdd, const S& mp, const S& Ip, const S& zero,
                        VecT<S>& Q) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  Q = VecT<S>::Constant(n1, zero);
  Eigen::Matrix<S, 2, Eigen::Dynamic> Jp = Eigen::Matrix<S, 2, Eigen::Dynamic>::Constant(2, n1, zero);
  Vec JA = Vec::Zero(n1);  // dA/dz is constant: A is linear in z
  S A = zero, Ad = zero, Add = zero;
  Vec2T<S> pdd(zero - model.gravity()[0], zero - model.gravity()[1]);

  auto add_point_force = [&](const Vec2T<S>& F) {  // Q += Jp^T F
    for (int j = 0; j < n1; ++j) Q[j] += Jp(0, j) * F[0] + Jp(1, j) * F[1];
  };
  auto add_moment = [&](const S& Mo) {  // Q += JA^T Mo
    for (int j = 0; j < n1; ++j)
      if (JA[j] != 0) Q[j] += JA[j] * Mo;
  };

  for (int i = 0; i < n; ++i) {
    const LinkModel& lm = model.link(i);
    const int N = lm.p.modes, f = lm.first_mode;
    A += z[i];
    Ad += zd[i];
    Add += zdd[i];
    JA[i] += 1;
    if (i > 0 && lm.p.hub_mass > 0) add_point_force(Vec2T<S>(lm.p.hub_mass * pdd[0], lm.p.hub_mass * pdd[1]));
    if (lm.p.hub_inertia > 0) add_moment(lm.p.hub_inertia * Add);

    const S c = cos(A), s = sin(A);
    const Vec2T<S> P = rotT(c, s, pdd);  // root acceleration in the link frame

    // Modal sums: first moment c_y, tip deflection e, tip slope sl, and their rates.
    S cy = zero, cdy = zero, cddy = zero, e = zero, ed = zero, edd = zero;
    S sl = zero, sld = zero, sldd = zero, wMw = zero, wMwd = zero, xwdd = zero;
    VecT<S> Md = VecT<S>::Constant(N, zero), Mdd = VecT<S>::Constant(N, zero);
    for (int k = 0; k < N; ++k) {
      const S& d = z[f + k];
      const S& dd = zd[f + k];
      const S& ddd = zdd[f + k];
      cy += lm.S[k] * d;
      cdy += lm.S[k] * dd;
      cddy += lm.S[k] * ddd;
      e += d;
      ed += dd;
      edd += ddd;
      sl += lm.tip_slope[k] * d;
      sld += lm.tip_slope[k] * dd;
      sldd += lm.tip_slope[k] * ddd;
      xwdd += lm.Sxk[k] * ddd;
      for (int l = 0; l < N; ++l) {
        Md[k] += lm.Mphi(k, l) * z[f + l];
        Mdd[k] += lm.Mphi(k, l) * zdd[f + l];
      }
    }
    for (int k = 0; k < N; ++k) {
      wMw += z[f + k] * Md[k];
      wMwd += zd[f + k] * Md[k];
    }
    const S Ad2 = Ad * Ad;
    // int mu a dx in the link frame, and the moment int mu (S u).a dx about the root.
    const S Fx = lm.mass * P[0] - Add * cy - Ad2 * lm.Sx - 2.0 * Ad * cdy;
    const S Fy = lm.mass * P[1] + Add * lm.Sx - Ad2 * cy + cddy;
    const S Mo = lm.Sx * P[1] - cy * P[0] + Add * (lm.Ixx + wMw) + 2.0 * Ad * wMwd + xwdd;
    add_point_force(rot<S>(c, s, Fx, Fy));
    add_moment(Mo);
    for (int k = 0; k < N; ++k)
      Q[f + k] += lm.S[k] * P[1] + Add * lm.Sxk[k] - Ad2 * Md[k] + Mdd[k];

    // Propagate to joint i+1 (the tip of link i): u = [L, e].
    const double L = lm.p.length;
    const Vec2T<S> acc = rot<S>(c, s, zero - Add * e - Ad2 * L - 2.0 * Ad * ed,
                             Add * L - Ad2 * e + edd);
    pdd += acc;
    const Vec2T<S> Ru = rot<S>(c, s, zero + L, e);
    for (int j = 0; j < n1; ++j)
      if (JA[j] != 0) {
        Jp(0, j) -= Ru[1] * JA[j];
        Jp(1, j) += Ru[0] * JA[j];
      }
    for (int k = 0; k < N; ++k) {  // dp/d delta_k = R [0, phi_k(L) = 1]
      Jp(0, f + k) -= s;
      Jp(1, f + k) += c;
    }
    A += sl;
    Ad += sld;
    Add += sldd;
    for (int k = 0; k < N; ++k) JA[f + k] += lm.tip_slope[k];
    // Elastic and damping forces of link i.
    for (int k = 0; k < N; ++k) {
      S Kd = zero;
      for (int l = 0; l < N; ++l) Kd += lm.K(k, l) * z[f + l];
      Q[f + k] += Kd + lm.damping[k] * zd[f + k];
    }
  }
  const S mt = mp + model.tip_mass(), It = Ip + model.tip_inertia();
  add_point_force(Vec2T<S>(mt * pdd[0], mt * pdd[1]));
  add_moment(It * Add);
}

// Forward kinematics in double: joint positions, tip Jacobian, dA/dz along the chain.
struct Kinematics {
  Mat positions;  // 2 x (n+1)
  Eigen::Matrix<double, 2, Eigen::Dynamic> Jtip;
  Vec JAtip;
  double Atip = 0;
};

// Visits each link with (i, root position p, R cos/sin, Jp, JA) before propagating.
template <class Visit>
Kinematics kinematics(const ArmModel& model, const CRefVec& z, Visit&& visit) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  Kinematics k;
  k.positions = Mat::Zero(2, n + 1);
  Eigen::Matrix<double, 2, Eigen::Dynamic> Jp = Eigen::Matrix<double, 2, Eigen::Dynamic>::Zero(2, n1);
  Vec JA = Vec::Zero(n1);
  Vec2 p = Vec2::Zero();
  double A = 0;
  for (int i = 0; i < n; ++i) {
    const LinkModel& lm = model.link(i);
    const int N = lm.p.modes, f = lm.first_mode;
    A += z[i];
    JA[i] += 1;
    const double c = cos(A), s = sin(A);
    visit(i, p, c, s, Jp, JA);
    double e = 0, sl = 0;
    for (int q = 0; q < N; ++q) {
      e += z[f + q];
      sl += lm.tip_slope[q] * z[f + q];
    }
    const Vec2 Ru = rot(c, s, lm.p.length, e);
    for (int j = 0; j < n1; ++j)
      if (JA[j] != 0) {
        Jp(0, j) -= Ru[1] * JA[j];
        Jp(1, j) += Ru[0] * JA[j];
      }
    for (int q = 0; q < N; ++q) {
      Jp(0, f + q) -= s;
      Jp(1, f + q) += c;
      JA[f + q] += lm.tip_slope[q];
    }
    p += Ru;
    A += sl;
    k.positions.col(i + 1) = p;
  }
  k.Jtip = Jp;
  k.JAtip = JA;
  k.Atip = A;
  return k;
}

struct NoVisit {
  template <class... Args>
  void operator()(Args&&...) const {}
};

void check_state(const ArmModel& model, const CRefVec& X, const char* name) {
  require_size(X, model.n_state(), name);
  require_finite(X, name);
}

void check_payload(const Payload& pl) {
  if (!(std::isfinite(pl.mass) && pl.mass >= 0))
    throw std::invalid_argument("payload_mass must be finite and >= 0, got " + std::to_string(pl.mass));
  if (!(std::isfinite(pl.inertia) && pl.inertia >= 0))
    throw std::invalid_argument("payload_inertia must be finite and >= 0, got " + std::to_string(pl.inertia));
}

// dID/d[z, z', m_p, I_p] at (z, z', z'') with AutoDiff type AD.
template <class AD>
void id_jacobian(const ArmModel& model, const CRefVec& z, const CRefVec& zd, const CRefVec& zdd,
                 const Payload& pl, Mat& out) {
  using D = typename AD::DerType;
  const int n1 = model.n_coordinates(), nd = 2 * n1 + 2;
  const D dz = D::Zero(nd);
  VecT<AD> za(n1), zda(n1), zdda(n1);
  for (int j = 0; j < n1; ++j) {
    za[j] = AD(z[j], nd, j);
    zda[j] = AD(zd[j], nd, n1 + j);
    zdda[j] = AD(zdd[j], dz);
  }
  AD mp(pl.mass, nd, 2 * n1), Ip(pl.inertia, nd, 2 * n1 + 1), zero(0.0, dz);
  VecT<AD> Q;
  inverse_dynamics_t<AD>(model, za, zda, zdda, mp, Ip, zero, Q);
  out.resize(n1, nd);
  for (int j = 0; j < n1; ++j) out.row(j) = Q[j].derivatives().transpose();
}

void id_jacobian_dispatch(const ArmModel& model, const CRefVec& z, const CRefVec& zd,
                          const CRefVec& zdd, const Payload& pl, Mat& out) {
  if (2 * model.n_coordinates() + 2 <= 64)
    id_jacobian<ADSmall>(model, z, zd, zdd, pl, out);
  else
    id_jacobian<ADLarge>(model, z, zd, zdd, pl, out);
}

}  // namespace

DynamicsData::DynamicsData(const ArmModel& model)
    : M(model.n_coordinates(), model.n_coordinates()),
      llt(model.n_coordinates()),
      b(model.n_coordinates()),
      zdd(model.n_coordinates()),
      dID(model.n_coordinates(), 2 * model.n_coordinates() + 2) {}

void mass_matrix(const ArmModel& model, const CRefVec& z, const Payload& pl, RefMat M) {
  const int n1 = model.n_coordinates();
  require_size(z, n1, "z");
  require_finite(z, "z");
  check_payload(pl);
  if (M.rows() != n1 || M.cols() != n1) throw std::invalid_argument("M must be n1 x n1");
  M.setZero();
  // M = sum over mass elements of mu J^T J, J = dr/dz = Jp + S R u JA + R [0;1] phi E.
  Kinematics k = kinematics(model, z, [&](int i, const Vec2&, double c, double s,
                                          const Eigen::Matrix<double, 2, Eigen::Dynamic>& Jp,
                                          const Vec& JA) {
    const LinkModel& lm = model.link(i);
    const int N = lm.p.modes, f = lm.first_mode;
    // G = R^T Jp: root velocity Jacobian in the link frame.
    Eigen::Matrix<double, 2, Eigen::Dynamic> G(2, n1);
    G.row(0) = c * Jp.row(0) + s * Jp.row(1);
    G.row(1) = c * Jp.row(1) - s * Jp.row(0);
    double cy = 0, wMw = 0;
    for (int q = 0; q < N; ++q) cy += lm.S[q] * z[f + q];
    if (N > 0) {
      Vec d = z.segment(f, N);
      wMw = d.dot(lm.Mphi * d);
    }
    // v_j = (S c) . G_j with S c = [-c_y, Sx].
    Vec v = -cy * G.row(0).transpose() + lm.Sx * G.row(1).transpose();
    M.noalias() += lm.mass * G.transpose() * G;
    M.noalias() += v * JA.transpose() + JA * v.transpose();
    M.noalias() += (lm.Ixx + wMw) * JA * JA.transpose();
    for (int q = 0; q < N; ++q) {
      Vec cross = lm.S[q] * G.row(1).transpose() + lm.Sxk[q] * JA;
      M.row(f + q) += cross.transpose();
      M.col(f + q) += cross;
    }
    if (N > 0) M.block(f, f, N, N) += lm.Mphi;
    if (i > 0 && lm.p.hub_mass > 0) M.noalias() += lm.p.hub_mass * Jp.transpose() * Jp;
    if (lm.p.hub_inertia > 0) M.noalias() += lm.p.hub_inertia * JA * JA.transpose();
  });
  const double mt = pl.mass + model.tip_mass(), It = pl.inertia + model.tip_inertia();
  M.noalias() += mt * k.Jtip.transpose() * k.Jtip + It * k.JAtip * k.JAtip.transpose();
}

void inverse_dynamics(const ArmModel& model, const CRefVec& z, const CRefVec& zd,
                      const CRefVec& zdd, const Payload& pl, RefVec Q) {
  const int n1 = model.n_coordinates();
  require_size(z, n1, "z");
  require_size(zd, n1, "zdot");
  require_size(zdd, n1, "zddot");
  require_size(Q, n1, "Q");
  require_finite(z, "z");
  require_finite(zd, "zdot");
  require_finite(zdd, "zddot");
  check_payload(pl);
  VecT<double> zz = z, zzd = zd, zzdd = zdd, out;
  inverse_dynamics_t<double>(model, zz, zzd, zzdd, pl.mass, pl.inertia, 0.0, out);
  Q = out;
}

void static_stiffness(const ArmModel& model, const CRefVec& z, const Payload& pl, RefMat Kz) {
  const int n1 = model.n_coordinates();
  require_size(z, n1, "z");
  require_finite(z, "z");
  check_payload(pl);
  if (Kz.rows() != n1 || Kz.cols() != n1) throw std::invalid_argument("Kz must be n1 x n1");
  Vec zero = Vec::Zero(n1);
  Mat d;
  id_jacobian_dispatch(model, z, zero, zero, pl, d);
  Kz = d.leftCols(n1);
}

void factorise_mass_matrix(const ArmModel& model, DynamicsData& data, const CRefVec& z,
                           const Payload& pl) {
  mass_matrix(model, z, pl, data.M);
  data.llt.compute(data.M);
  if (data.llt.info() != Eigen::Success || !data.M.allFinite())
    throw std::runtime_error("mass matrix is not positive definite at this state");
}

void state_derivative(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                      const CRefVec& tau, const Payload& pl, RefVec Xdot) {
  const int n1 = model.n_coordinates(), n = model.n_links();
  check_state(model, X, "X");
  require_size(tau, n, "tau");
  require_finite(tau, "tau");
  require_size(Xdot, 2 * n1, "Xdot");
  check_payload(pl);
  const auto z = X.head(n1), zd = X.tail(n1);
  factorise_mass_matrix(model, data, z, pl);
  VecT<double> zz = z, zzd = zd, zero = Vec::Zero(n1), b;
  inverse_dynamics_t<double>(model, zz, zzd, zero, pl.mass, pl.inertia, 0.0, b);
  b.head(n) -= tau;
  data.zdd = data.llt.solve(-b);
  Xdot.head(n1) = zd;
  Xdot.tail(n1) = data.zdd;
}

void state_derivative_jacobians(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                                const CRefVec& tau, const Payload& pl, RefVec Xdot, RefMat fX,
                                RefMat fT, RefVec fm, RefVec fI) {
  const int n1 = model.n_coordinates(), n = model.n_links();
  if (fX.rows() != 2 * n1 || fX.cols() != 2 * n1 || fT.rows() != 2 * n1 || fT.cols() != n ||
      fm.size() != 2 * n1 || fI.size() != 2 * n1)
    throw std::invalid_argument("Jacobian output buffers have the wrong shape");
  state_derivative(model, data, X, tau, pl, Xdot);
  id_jacobian_dispatch(model, X.head(n1), X.tail(n1), data.zdd, pl, data.dID);
  data.dID *= -1.0;
  data.llt.solveInPlace(data.dID);  // -M^-1 dID
  fX.topRows(n1).setZero();
  fX.topRightCorner(n1, n1).setIdentity();
  fX.bottomRows(n1) = data.dID.leftCols(2 * n1);
  fT.topRows(n1).setZero();
  fT.bottomRows(n1) = data.llt.solve(Mat::Identity(n1, n));
  fm.head(n1).setZero();
  fm.tail(n1) = data.dID.col(2 * n1);
  fI.head(n1).setZero();
  fI.tail(n1) = data.dID.col(2 * n1 + 1);
}

double kinetic_energy(const ArmModel& model, const CRefVec& X, const Payload& pl) {
  const int n1 = model.n_coordinates();
  check_state(model, X, "X");
  Mat M(n1, n1);
  mass_matrix(model, X.head(n1), pl, M);
  return 0.5 * X.tail(n1).dot(M * X.tail(n1));
}

double potential_energy(const ArmModel& model, const CRefVec& z, const Payload& pl) {
  require_size(z, model.n_coordinates(), "z");
  require_finite(z, "z");
  check_payload(pl);
  double V = 0;
  const Vec2& g = model.gravity();
  Kinematics k = kinematics(model, z, [&](int i, const Vec2& p, double c, double s,
                                          const Eigen::Matrix<double, 2, Eigen::Dynamic>&,
                                          const Vec&) {
    const LinkModel& lm = model.link(i);
    const int N = lm.p.modes, f = lm.first_mode;
    double cy = 0;
    if (N > 0) {
      Vec d = z.segment(f, N);
      V += 0.5 * d.dot(lm.K * d);
      cy = lm.S.dot(d);
    }
    const Vec2 first_moment = lm.mass * p + rot(c, s, lm.Sx, cy);
    V -= g.dot(first_moment);
    if (i > 0) V -= lm.p.hub_mass * g.dot(p);
  });
  V -= (pl.mass + model.tip_mass()) * g.dot(k.positions.col(model.n_links()));
  return V;
}

Mat joint_positions(const ArmModel& model, const CRefVec& z) {
  require_size(z, model.n_coordinates(), "z");
  require_finite(z, "z");
  return kinematics(model, z, NoVisit{}).positions;
}

Vec2 tip_position(const ArmModel& model, const CRefVec& z) {
  return joint_positions(model, z).col(model.n_links());
}

Mat tip_jacobian(const ArmModel& model, const CRefVec& z) {
  require_size(z, model.n_coordinates(), "z");
  require_finite(z, "z");
  return kinematics(model, z, NoVisit{}).Jtip;
}

double tip_angle(const ArmModel& model, const CRefVec& z) {
  require_size(z, model.n_coordinates(), "z");
  require_finite(z, "z");
  return kinematics(model, z, NoVisit{}).Atip;
}

Vec2 tip_deviation(const ArmModel& model, const CRefVec& z,
                   Eigen::Ref<Eigen::Matrix<double, 2, Eigen::Dynamic>> J) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  require_size(z, n1, "z");
  require_finite(z, "z");
  if (J.cols() != n1) throw std::invalid_argument("J must be 2 x n1");
  Vec zr = Vec::Zero(n1);
  zr.head(n) = z.head(n);
  Kinematics kf = kinematics(model, z, NoVisit{});
  Kinematics kr = kinematics(model, zr, NoVisit{});
  J = kf.Jtip;
  J.leftCols(n) -= kr.Jtip.leftCols(n);
  return kf.positions.col(n) - kr.positions.col(n);
}

Mat link_shape(const ArmModel& model, const CRefVec& z, int samples_per_link) {
  require_size(z, model.n_coordinates(), "z");
  require_finite(z, "z");
  if (samples_per_link < 2) throw std::invalid_argument("samples_per_link must be >= 2");
  const int n = model.n_links();
  Mat out(2, n * samples_per_link);
  kinematics(model, z, [&](int i, const Vec2& p, double c, double s,
                           const Eigen::Matrix<double, 2, Eigen::Dynamic>&, const Vec&) {
    const LinkModel& lm = model.link(i);
    for (int q = 0; q < samples_per_link; ++q) {
      double x = lm.p.length * q / (samples_per_link - 1), w = 0;
      for (int k = 0; k < lm.p.modes; ++k) w += lm.shapes[k].value(x) * z[lm.first_mode + k];
      out.col(i * samples_per_link + q) = p + rot(c, s, x, w);
    }
  });
  return out;
}

}  // namespace flexdlcc
