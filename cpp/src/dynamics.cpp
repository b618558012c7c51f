#include "flexdlcc/dynamics.hpp"

#include <unsupported/Eigen/AutoDiff>
#include <cmath>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace flexdlcc {

namespace {

// The kernels' local vectors: VecT<S, Max> holds at most Max entries on the stack
// (Eigen::Dynamic: on the heap). Evaluated for an arm of up to kStackCoordinates coordinates,
// f and its Jacobians allocate nothing: the paper arm's rollout spent an eighth of its time in
// malloc and free of these small buffers (py-spy, 4080 RK4 sub-steps a rollout).
constexpr int kStackCoordinates = 32;
template <class S, int Max = Eigen::Dynamic>
using VecT = Eigen::Matrix<S, Eigen::Dynamic, 1, 0, Max, 1>;
template <class S, int Max = Eigen::Dynamic>
using Mat2T = Eigen::Matrix<S, 2, Eigen::Dynamic, 0, 2, Max>;
template <class S>
using Vec2T = Eigen::Matrix<S, 2, 1>;
// f(std::integral_constant<int, Max>{}): Max = kStackCoordinates for an arm of up to that many
// coordinates n1, Eigen::Dynamic beyond.
template <class F>
void by_storage(int n1, F&& f) {
  if (n1 <= kStackCoordinates)
    f(std::integral_constant<int, kStackCoordinates>{});
  else
    f(std::integral_constant<int, Eigen::Dynamic>{});
}
// At most kMaxModesPerLink modal entries of one link (Max bounded), else the heap.
constexpr int modal_max(int Max) { return Max == Eigen::Dynamic ? Eigen::Dynamic : kMaxModesPerLink; }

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
template <class S, int Max = Eigen::Dynamic>
void inverse_dynamics_t(const ArmModel& model, const VecT<S, Max>& z, const VecT<S, Max>& zd,
                        const VecT<S, Max>& zdd, const S& mp, const S& Ip, const S& zero,
                        VecT<S, Max>& Q) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  Q = VecT<S, Max>::Constant(n1, zero);
  Mat2T<S, Max> Jp = Mat2T<S, Max>::Constant(2, n1, zero);
  VecT<double, Max> JA = VecT<double, Max>::Zero(n1);  // dA/dz is constant: A is linear in z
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
    VecT<S, modal_max(Max)> Md = VecT<S, modal_max(Max)>::Constant(N, zero), Mdd = Md;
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

// Forward kinematics in double: joint positions, tip Jacobian, dA/dz along the chain (local
// storage as VecT<double, Max>).
template <int Max = Eigen::Dynamic>
struct Kinematics {
  Mat2T<double, Max == Eigen::Dynamic ? Eigen::Dynamic : Max + 1> positions;  // 2 x (n+1)
  Mat2T<double, Max> Jtip;
  VecT<double, Max> JAtip;
  double Atip = 0;
};

// Visits each link with (i, root position p, R cos/sin, Jp, JA) before propagating.
template <int Max = Eigen::Dynamic, class Visit>
Kinematics<Max> kinematics(const ArmModel& model, const CRefVec& z, Visit&& visit) {
  const int n = model.n_links(), n1 = model.n_coordinates();
  Kinematics<Max> k;
  k.positions.setZero(2, n + 1);
  Mat2T<double, Max> Jp = Mat2T<double, Max>::Zero(2, n1);
  VecT<double, Max> JA = VecT<double, Max>::Zero(n1);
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
template <class AD, int Max>
void id_jacobian(const ArmModel& model, const CRefVec& z, const CRefVec& zd, const CRefVec& zdd,
                 const Payload& pl, Mat& out) {
  using D = typename AD::DerType;
  const int n1 = model.n_coordinates(), nd = 2 * n1 + 2;
  const D dz = D::Zero(nd);
  VecT<AD, Max> za(n1), zda(n1), zdda(n1);
  for (int j = 0; j < n1; ++j) {
    za[j] = AD(z[j], nd, j);
    zda[j] = AD(zd[j], nd, n1 + j);
    zdda[j] = AD(zdd[j], dz);
  }
  AD mp(pl.mass, nd, 2 * n1), Ip(pl.inertia, nd, 2 * n1 + 1), zero(0.0, dz);
  VecT<AD, Max> Q;
  inverse_dynamics_t<AD, Max>(model, za, zda, zdda, mp, Ip, zero, Q);
  out.resize(n1, nd);
  for (int j = 0; j < n1; ++j) out.row(j) = Q[j].derivatives().transpose();
}

// Calls fixed(std::integral_constant<int, N>) for an arm of N = 2 or 4 coordinates (one or two
// links of one mode each, the flexible arms met most), general() otherwise: kernels of fixed
// size that the compiler unrolls. Measured on the paper arm (n1 = 4): the rollout twice as
// fast with a fixed-size M and Cholesky factor, the linearisation's AutoDiff more than twice
// with 2 n1 + 2 = 10 fixed derivative directions. Each size costs about 15 s of compile time
// (this file: 28 s without, 3 min with six sizes), hence two. f with and without its
// Jacobians takes the same path, so that a rollout and a linearisation agree bit for bit.
template <class Fixed, class General>
void by_coordinates(int n1, Fixed&& fixed, General&& general) {
  switch (n1) {
    case 2: return fixed(std::integral_constant<int, 2>{});
    case 4: return fixed(std::integral_constant<int, 4>{});
    default: return general();
  }
}

// AutoDiff scalars of a fixed number N of derivative directions.
template <int N>
using ADFixed = Eigen::AutoDiffScalar<Eigen::Matrix<double, N, 1>>;

void id_jacobian_dispatch(const ArmModel& model, const CRefVec& z, const CRefVec& zd,
                          const CRefVec& zdd, const Payload& pl, Mat& out) {
  by_coordinates(
      model.n_coordinates(),
      [&](auto size) {
        constexpr int N = decltype(size)::value;
        id_jacobian<ADFixed<2 * N + 2>, N>(model, z, zd, zdd, pl, out);
      },
      [&] {
        if (2 * model.n_coordinates() + 2 <= 64)
          id_jacobian<ADSmall, kStackCoordinates>(model, z, zd, zdd, pl, out);
        else
          id_jacobian<ADLarge, Eigen::Dynamic>(model, z, zd, zdd, pl, out);
      });
}

}  // namespace

DynamicsData::DynamicsData(const ArmModel& model)
    : M(model.n_coordinates(), model.n_coordinates()),
      llt(model.n_coordinates()),
      b(model.n_coordinates()),
      zdd(model.n_coordinates()),
      dID(model.n_coordinates(), 2 * model.n_coordinates() + 2) {}

namespace {

// M = sum over mass elements of mu J^T J, J = dr/dz = Jp + S R u JA + R [0;1] phi E, with
// local storage VecT<double, Max>.
template <int Max, class Out>
void mass_matrix_t(const ArmModel& model, const CRefVec& z, const Payload& pl, Out& M) {
  const int n1 = model.n_coordinates();
  M.setZero();
  auto k = kinematics<Max>(model, z, [&](int i, const Vec2&, double c, double s, const Mat2T<double, Max>& Jp,
                                         const VecT<double, Max>& JA) {
    const LinkModel& lm = model.link(i);
    const int N = lm.p.modes, f = lm.first_mode;
    // G = R^T Jp: root velocity Jacobian in the link frame.
    Mat2T<double, Max> G(2, n1);
    G.row(0) = c * Jp.row(0) + s * Jp.row(1);
    G.row(1) = c * Jp.row(1) - s * Jp.row(0);
    double cy = 0, wMw = 0;
    for (int q = 0; q < N; ++q) cy += lm.S[q] * z[f + q];
    for (int q = 0; q < N; ++q) {  // d' Mphi d, d = z(f .. f+N)
      double row = 0;
      for (int r = 0; r < N; ++r) row += lm.Mphi(q, r) * z[f + r];
      wMw += z[f + q] * row;
    }
    // v_j = (S c) . G_j with S c = [-c_y, Sx].
    const VecT<double, Max> v = -cy * G.row(0).transpose() + lm.Sx * G.row(1).transpose();
    M.noalias() += lm.mass * G.transpose() * G;
    M.noalias() += v * JA.transpose() + JA * v.transpose();
    M.noalias() += (lm.Ixx + wMw) * JA * JA.transpose();
    for (int q = 0; q < N; ++q) {
      const VecT<double, Max> cross = lm.S[q] * G.row(1).transpose() + lm.Sxk[q] * JA;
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

// The forces b of f = M^-1 (B tau - b) into data.b, with local storage VecT<double, Max>.
template <int Max>
void bias_forces_t(const ArmModel& model, const CRefVec& z, const CRefVec& zd, const Payload& pl, Vec& b) {
  const int n1 = model.n_coordinates();
  const VecT<double, Max> zz = z, zzd = zd, zero = VecT<double, Max>::Zero(n1);
  VecT<double, Max> out;
  inverse_dynamics_t<double, Max>(model, zz, zzd, zero, pl.mass, pl.inertia, 0.0, out);
  b = out;
}

}  // namespace

void mass_matrix(const ArmModel& model, const CRefVec& z, const Payload& pl, RefMat M) {
  const int n1 = model.n_coordinates();
  require_size(z, n1, "z");
  require_finite(z, "z");
  check_payload(pl);
  if (M.rows() != n1 || M.cols() != n1) throw std::invalid_argument("M must be n1 x n1");
  by_storage(n1, [&](auto max) { mass_matrix_t<decltype(max)::value>(model, z, pl, M); });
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

namespace {

void check_state_derivative_input(const ArmModel& model, const CRefVec& X, const CRefVec& tau, const Payload& pl,
                                  const RefVec& Xdot) {
  check_state(model, X, "X");
  require_size(tau, model.n_links(), "tau");
  require_finite(tau, "tau");
  require_size(Xdot, 2 * model.n_coordinates(), "Xdot");
  check_payload(pl);
}

// f(X, tau) for an arm of exactly N coordinates: M and its Cholesky factor llt of fixed size,
// on the stack.
template <int N>
void state_derivative_fixed(const ArmModel& model, DynamicsData& data, const CRefVec& X, const CRefVec& tau,
                            const Payload& pl, RefVec Xdot, Eigen::LLT<Eigen::Matrix<double, N, N>>& llt) {
  const auto z = X.head(N), zd = X.tail(N);
  Eigen::Matrix<double, N, N> M;
  mass_matrix_t<N>(model, z, pl, M);
  llt.compute(M);
  if (llt.info() != Eigen::Success || !M.allFinite())
    throw std::runtime_error("mass matrix is not positive definite at this state");
  bias_forces_t<N>(model, z, zd, pl, data.b);
  data.b.head(model.n_links()) -= tau;
  Eigen::Matrix<double, N, 1> zdd = -data.b;
  llt.solveInPlace(zdd);
  data.zdd = zdd;
  Xdot.head(N) = zd;
  Xdot.tail(N) = zdd;
}

// f(X, tau) for any arm, factorising M into data.llt.
void state_derivative_factorised(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                                 const CRefVec& tau, const Payload& pl, RefVec Xdot) {
  const int n1 = model.n_coordinates(), n = model.n_links();
  const auto z = X.head(n1), zd = X.tail(n1);
  factorise_mass_matrix(model, data, z, pl);
  by_storage(n1, [&](auto max) { bias_forces_t<decltype(max)::value>(model, z, zd, pl, data.b); });
  data.b.head(n) -= tau;
  data.zdd = -data.b;
  data.llt.solveInPlace(data.zdd);
  Xdot.head(n1) = zd;
  Xdot.tail(n1) = data.zdd;
}

// The Jacobians of f at data.zdd = f's accelerations, llt the Cholesky factor of M.
template <class Factor>
void jacobians_from(const ArmModel& model, DynamicsData& data, const CRefVec& X, const Payload& pl,
                    const Factor& llt, RefMat fX, RefMat fT, RefVec fm, RefVec fI) {
  const int n1 = model.n_coordinates(), n = model.n_links();
  id_jacobian_dispatch(model, X.head(n1), X.tail(n1), data.zdd, pl, data.dID);
  data.dID *= -1.0;
  llt.solveInPlace(data.dID);  // -M^-1 dID
  fX.topRows(n1).setZero();
  fX.topRightCorner(n1, n1).setIdentity();
  fX.bottomRows(n1) = data.dID.leftCols(2 * n1);
  fT.topRows(n1).setZero();
  fT.bottomRows(n1) = llt.solve(Mat::Identity(n1, n));
  fm.head(n1).setZero();
  fm.tail(n1) = data.dID.col(2 * n1);
  fI.head(n1).setZero();
  fI.tail(n1) = data.dID.col(2 * n1 + 1);
}

// f(X, tau) into Xdot, then then(llt) with the Cholesky factor of M it used (fixed-size for the
// arm sizes of by_coordinates, data.llt otherwise).
template <class Then>
void state_derivative_then(const ArmModel& model, DynamicsData& data, const CRefVec& X, const CRefVec& tau,
                           const Payload& pl, RefVec Xdot, Then&& then) {
  check_state_derivative_input(model, X, tau, pl, Xdot);
  by_coordinates(
      model.n_coordinates(),
      [&](auto size) {
        constexpr int N = decltype(size)::value;
        Eigen::LLT<Eigen::Matrix<double, N, N>> llt;
        state_derivative_fixed<N>(model, data, X, tau, pl, Xdot, llt);
        then(llt);
      },
      [&] {
        state_derivative_factorised(model, data, X, tau, pl, Xdot);
        then(data.llt);
      });
}

}  // namespace

void state_derivative(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                      const CRefVec& tau, const Payload& pl, RefVec Xdot) {
  state_derivative_then(model, data, X, tau, pl, Xdot, [](const auto&) {});
}

void state_derivative_jacobians(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                                const CRefVec& tau, const Payload& pl, RefVec Xdot, RefMat fX,
                                RefMat fT, RefVec fm, RefVec fI) {
  const int n1 = model.n_coordinates(), n = model.n_links();
  if (fX.rows() != 2 * n1 || fX.cols() != 2 * n1 || fT.rows() != 2 * n1 || fT.cols() != n ||
      fm.size() != 2 * n1 || fI.size() != 2 * n1)
    throw std::invalid_argument("Jacobian output buffers have the wrong shape");
  state_derivative_then(model, data, X, tau, pl, Xdot,
                        [&](const auto& llt) { jacobians_from(model, data, X, pl, llt, fX, fT, fm, fI); });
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
  auto k = kinematics(model, z, [&](int i, const Vec2& p, double c, double s, const Mat2T<double>&,
                                    const VecT<double>&) {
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
  const auto kf = kinematics(model, z, NoVisit{});
  const auto kr = kinematics(model, zr, NoVisit{});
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
  kinematics(model, z, [&](int i, const Vec2& p, double c, double s, const Mat2T<double>&, const VecT<double>&) {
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
