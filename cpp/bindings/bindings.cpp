// Thin pybind11 layer: converts numpy <-> Eigen and calls the core. No logic here.
// Time series cross as C-contiguous (K, width) numpy arrays, which are exactly the memory
// of column-major (width, K) Eigen matrices: mapped, not copied.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "flexdlcc/discretisation.hpp"
#include "flexdlcc/dynamics.hpp"
#include "flexdlcc/hessian.hpp"
#include "flexdlcc/lp_assembly.hpp"
#include "flexdlcc/transition.hpp"
#include "flexdlcc/model.hpp"
#include "flexdlcc/simulation.hpp"

namespace py = pybind11;
using namespace flexdlcc;

namespace {

using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using ConstMap = Eigen::Map<const Mat>;
using MutMap = Eigen::Map<Mat>;

// (K, width) C-contiguous array -> (width, K) column-major view.
ConstMap series_view(const CArray& a, Eigen::Index width, const char* name) {
  if (a.ndim() != 2 || a.shape(1) != width)
    throw std::invalid_argument(std::string(name) + " must have shape (K, " + std::to_string(width) +
                                "), got ndim " + std::to_string(a.ndim()) +
                                (a.ndim() == 2 ? " shape (" + std::to_string(a.shape(0)) + ", " + std::to_string(a.shape(1)) + ")" : std::string()));
  return ConstMap(a.data(), width, a.shape(0));
}

Eigen::Map<const Vec> vector_view(const CArray& a, const char* name) {
  if (a.ndim() != 1) throw std::invalid_argument(std::string(name) + " must be a 1-D array");
  return Eigen::Map<const Vec>(a.data(), a.shape(0));
}

// Numeric input arrays: numpy's forcecast (and the Eigen caster) would silently convert
// complex (dropping the imaginary part), bool, string and object arrays to double. Only real
// dtypes (float, signed/unsigned integer) are accepted; anything else is a TypeError that
// names the argument. Strided, transposed and Fortran-order arrays are copied to C order.
py::array real_dtype(const py::handle& h, const char* name) {
  static const py::object asarray = py::module_::import("numpy").attr("asarray");
  py::array a = asarray(h);
  const char k = a.dtype().kind();
  if (k != 'f' && k != 'i' && k != 'u')
    throw py::type_error(std::string(name) + " must be an array of real numbers (float or integer), got dtype " +
                         py::str(a.dtype()).cast<std::string>());
  return a;
}

CArray as_carray(const py::handle& h, const char* name) {
  CArray a = CArray::ensure(real_dtype(h, name));
  if (!a) throw py::type_error(std::string(name) + ": cannot convert to a float64 array");
  return a;
}

Vec as_vec(const py::handle& h, const char* name) {
  CArray a = as_carray(h, name);
  if (a.ndim() != 1)
    throw std::invalid_argument(std::string(name) + " must be a 1-D array, got ndim " + std::to_string(a.ndim()));
  return Eigen::Map<const Vec>(a.data(), a.shape(0));
}

Mat as_mat(const py::handle& h, const char* name) {
  CArray a = as_carray(h, name);
  if (a.ndim() != 2)
    throw std::invalid_argument(std::string(name) + " must be a 2-D array, got ndim " + std::to_string(a.ndim()));
  Mat out(a.shape(0), a.shape(1));
  auto r = a.unchecked<2>();
  for (Eigen::Index i = 0; i < out.rows(); ++i)
    for (Eigen::Index j = 0; j < out.cols(); ++j) out(i, j) = r(i, j);
  return out;
}

void require_finite_output(const Eigen::Ref<const Mat>& r, const char* what) {
  if (!r.allFinite())
    throw std::invalid_argument(std::string(what) + ": non-finite result (inputs too large in magnitude)");
}

CArray new_series(Eigen::Index K, Eigen::Index width) { return CArray({K, width}); }

MutMap series_out(CArray& a) { return MutMap(a.mutable_data(), a.shape(1), a.shape(0)); }

// (m, rows, cols) C-order stack of matrices from column blocks of a column-major matrix.
CArray stack_blocks(const Mat& blocks, int rows, int cols, int m) {
  CArray out({m, rows, cols});
  auto r = out.mutable_unchecked<3>();
  for (int j = 0; j < m; ++j)
    for (int a = 0; a < rows; ++a)
      for (int b = 0; b < cols; ++b) r(j, a, b) = blocks(a, cols * j + b);
  return out;
}

Payload payload(double m, double I) { return Payload{m, I}; }

// An iterate from Python: states (m+1, 2n1) and torques (K, n), held as C-contiguous arrays
// and viewed as Eigen matrices (2n1 x (m+1), n x K).
struct Trajectory {
  CArray X, T;
  ConstMap Xv, Tv;
  Trajectory(const ArmModel& a, const py::object& X_, const py::object& T_)
      : X(as_carray(X_, "Xs")), T(as_carray(T_, "T")), Xv(series_view(X, a.n_state(), "states")),
        Tv(series_view(T, a.n_links(), "T")) {}
};

DiscreteMap make_map(const std::string& scheme, int n_sub, double Omega) {
  DiscreteMap dm;
  dm.scheme = scheme_from_string(scheme);
  dm.n_sub = n_sub;
  dm.Omega = Omega;
  dm.validate();
  return dm;
}

// A vector setting, converted and checked by as_vec on assignment.
template <class C>
void vec_field(py::class_<C>& cls, const char* name, Vec C::*member) {
  cls.def_property(
      name, [member](const C& s) { return s.*member; },
      [member, name](C& s, const py::object& v) { s.*member = as_vec(v, name); });
}

}  // namespace

PYBIND11_MODULE(_core, mod) {
  mod.doc() = "flexdlcc C++ core: flexible-arm dynamics, discrete maps, ILP assembly";
  mod.attr("MAX_MODES_PER_LINK") = kMaxModesPerLink;
  mod.def("clamped_free_root", &clamped_free_root, py::arg("k"),
          "k-th root beta_k L of 1 + cos(x) cosh(x) = 0 (k >= 1).");

  py::class_<ArmModel>(mod, "ArmModel")
      .def(py::init([](const std::vector<double>& length, const std::vector<double>& mu,
                       const std::vector<double>& EI, const std::vector<int>& modes,
                       const std::vector<double>& hub_mass, const std::vector<double>& hub_inertia,
                       const std::vector<double>& damping, double tip_mass, double tip_inertia,
                       const py::object& gravity_) {
             const Vec g = as_vec(gravity_, "gravity");
             if (g.size() != 2) throw std::invalid_argument("gravity must have 2 entries, got " + std::to_string(g.size()));
             const Vec2 gravity = g;
             const std::size_t n = length.size();
             if (mu.size() != n || EI.size() != n || modes.size() != n || hub_mass.size() != n ||
                 hub_inertia.size() != n || damping.size() != n)
               throw std::invalid_argument("link parameter lists must all have the same length");
             ArmParams p;
             for (std::size_t i = 0; i < n; ++i)
               p.links.push_back(LinkParams{length[i], mu[i], EI[i], modes[i], hub_mass[i],
                                            hub_inertia[i], damping[i]});
             p.tip_mass = tip_mass;
             p.tip_inertia = tip_inertia;
             p.gravity = gravity;
             return ArmModel(p);
           }),
           py::arg("length"), py::arg("mass_per_length"), py::arg("EI"), py::arg("modes"),
           py::arg("hub_mass"), py::arg("hub_inertia"), py::arg("damping_ratio"),
           py::arg("tip_mass"), py::arg("tip_inertia"), py::arg("gravity"))
      .def_property_readonly("n_links", &ArmModel::n_links)
      .def_property_readonly("n_coordinates", &ArmModel::n_coordinates)
      .def_property_readonly("n_state", &ArmModel::n_state)
      .def("link_constants",
           [](const ArmModel& a, int i) {
             if (i < 0 || i >= a.n_links()) throw std::invalid_argument("link index out of range");
             const LinkModel& l = a.link(i);
             py::dict d;
             d["mass"] = l.mass;
             d["Sx"] = l.Sx;
             d["Ixx"] = l.Ixx;
             d["S"] = l.S;
             d["Sxk"] = l.Sxk;
             d["Mphi"] = l.Mphi;
             d["K"] = l.K;
             d["tip_slope"] = l.tip_slope;
             d["omega"] = l.omega;
             d["damping"] = l.damping;
             d["first_mode"] = l.first_mode;
             return d;
           },
           py::arg("i"), "Modal integrals of link i (SI units).")
      .def("mode_shape",
           [](const ArmModel& a, int i, int k, const py::object& x_) {
             const Vec x = as_vec(x_, "x");
             if (i < 0 || i >= a.n_links()) throw std::invalid_argument("link index out of range");
             const LinkModel& l = a.link(i);
             if (k < 0 || k >= l.p.modes) throw std::invalid_argument("mode index out of range");
             if (!x.allFinite()) throw std::invalid_argument("x must be finite");
             Mat out(x.size(), 3);
             for (Eigen::Index q = 0; q < x.size(); ++q) {
               out(q, 0) = l.shapes[k].value(x[q]);
               out(q, 1) = l.shapes[k].slope(x[q]);
               out(q, 2) = l.shapes[k].curvature(x[q]);
             }
             return out;
           },
           py::arg("i"), py::arg("k"), py::arg("x"),
           "phi, phi', phi'' of mode k of link i at abscissae x (columns).")
      .def("mass_matrix",
           [](const ArmModel& a, const py::object& z_, double mp, double Ip) {
             const Vec z = as_vec(z_, "z");
             Mat M(a.n_coordinates(), a.n_coordinates());
             mass_matrix(a, z, payload(mp, Ip), M);
             return M;
           },
           py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("inverse_dynamics",
           [](const ArmModel& a, const py::object& z_, const py::object& zd_, const py::object& zdd_, double mp, double Ip) {
             const Vec z = as_vec(z_, "z"); const Vec zd = as_vec(zd_, "zd"); const Vec zdd = as_vec(zdd_, "zdd");
             Vec Q(a.n_coordinates());
             inverse_dynamics(a, z, zd, zdd, payload(mp, Ip), Q);
             return Q;
           },
           py::arg("z"), py::arg("zdot"), py::arg("zddot"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("static_stiffness",
           [](const ArmModel& a, const py::object& z_, double mp, double Ip) {
             const Vec z = as_vec(z_, "z");
             Mat K(a.n_coordinates(), a.n_coordinates());
             static_stiffness(a, z, payload(mp, Ip), K);
             return K;
           },
           py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("state_derivative",
           [](const ArmModel& a, const py::object& X_, const py::object& tau_, double mp, double Ip) {
             const Vec X = as_vec(X_, "X"); const Vec tau = as_vec(tau_, "tau");
             DynamicsData d(a);
             Vec Xd(a.n_state());
             state_derivative(a, d, X, tau, payload(mp, Ip), Xd);
             return Xd;
           },
           py::arg("X"), py::arg("tau"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("state_derivative_jacobians",
           [](const ArmModel& a, const py::object& X_, const py::object& tau_, double mp, double Ip) {
             const Vec X = as_vec(X_, "X"); const Vec tau = as_vec(tau_, "tau");
             DynamicsData d(a);
             const int ns = a.n_state(), n = a.n_links();
             Vec Xd(ns), fm(ns), fI(ns);
             Mat fX(ns, ns), fT(ns, n);
             state_derivative_jacobians(a, d, X, tau, payload(mp, Ip), Xd, fX, fT, fm, fI);
             return py::make_tuple(Xd, fX, fT, fm, fI);
           },
           py::arg("X"), py::arg("tau"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("state_derivative_batch",
           [](const ArmModel& a, const py::object& X_, const py::object& tau_, double mp, double Ip, bool jacobians) {
             const CArray X = as_carray(X_, "X"); const CArray tau = as_carray(tau_, "tau");
             auto Xv = series_view(X, a.n_state(), "X");
             auto Tv = series_view(tau, a.n_links(), "tau");
             if (Xv.cols() != Tv.cols()) throw std::invalid_argument("X and tau must have the same number of rows");
             const Eigen::Index K = Xv.cols();
             const int ns = a.n_state(), n = a.n_links();
             CArray out = new_series(K, ns);
             auto O = series_out(out);
             {
               py::gil_scoped_release release;
               DynamicsData d(a);
               Mat fX(ns, ns), fT(ns, n);
               Vec Xd(ns), fm(ns), fI(ns);
               for (Eigen::Index k = 0; k < K; ++k) {
                 if (jacobians)
                   state_derivative_jacobians(a, d, Xv.col(k), Tv.col(k), payload(mp, Ip), Xd, fX, fT, fm, fI);
                 else
                   state_derivative(a, d, Xv.col(k), Tv.col(k), payload(mp, Ip), Xd);
                 O.col(k) = Xd;
               }
             }
             return out;
           },
           py::arg("X"), py::arg("tau"), py::arg("payload_mass"), py::arg("payload_inertia"),
           py::arg("jacobians") = false,
           "f at K states (rows of X, tau); with jacobians=True also evaluates (and discards) "
           "the exact Jacobians, for timing.")
      .def("kinetic_energy",
           [](const ArmModel& a, const py::object& X_, double mp, double Ip) {
             const Vec X = as_vec(X_, "X"); return kinetic_energy(a, X, payload(mp, Ip)); },
           py::arg("X"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("potential_energy",
           [](const ArmModel& a, const py::object& z_, double mp, double Ip) {
             const Vec z = as_vec(z_, "z"); return potential_energy(a, z, payload(mp, Ip)); },
           py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("joint_positions",
           [](const ArmModel& a, const py::object& z_) {
             const Vec z = as_vec(z_, "z"); return Mat(joint_positions(a, z).transpose()); },
           py::arg("z"))
      .def("tip_jacobian", [](const ArmModel& a, const py::object& z_) {
             const Vec z = as_vec(z_, "z"); return tip_jacobian(a, z); }, py::arg("z"))
      .def("tip_angle", [](const ArmModel& a, const py::object& z_) {
             const Vec z = as_vec(z_, "z"); return tip_angle(a, z); }, py::arg("z"))
      .def("tip_deviation",
           [](const ArmModel& a, const py::object& z_) {
             const Vec z = as_vec(z_, "z");
             Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, a.n_coordinates());
             Vec2 d = tip_deviation(a, z, J);
             return py::make_tuple(d, Mat(J));
           },
           py::arg("z"))
      .def("tip_paths",
           [](const ArmModel& a, const py::object& X_) {
             const CArray X = as_carray(X_, "X");
             auto Xv = series_view(X, a.n_state(), "X");
             const int n = a.n_links(), n1 = a.n_coordinates();
             CArray tip = new_series(Xv.cols(), 2), rigid = new_series(Xv.cols(), 2);
             auto T = series_out(tip), R = series_out(rigid);
             Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, n1);
             for (Eigen::Index k = 0; k < Xv.cols(); ++k) {
               Vec z = Xv.col(k).head(n1);
               Vec2 d = tip_deviation(a, z, J);
               T.col(k) = tip_position(a, z);
               R.col(k) = T.col(k) - d;
             }
             (void)n;
             require_finite_output(T, "tip_paths");
             require_finite_output(R, "tip_paths");
             return py::make_tuple(tip, rigid);
           },
           py::arg("X"), "Tip positions (K, 2) and rigid-pose tip positions (K, 2) along states X (K, 2 n1).")
      .def("link_shape",
           [](const ArmModel& a, const py::object& z_, int samples) {
             const Vec z = as_vec(z_, "z"); return Mat(link_shape(a, z, samples).transpose()); },
           py::arg("z"), py::arg("samples_per_link"))
      .def("max_natural_frequency",
           [](const ArmModel& a, const py::object& z_, double mp, double Ip) {
             const Vec z = as_vec(z_, "z"); return max_natural_frequency(a, z, payload(mp, Ip)); },
           py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"))
      .def("interval_map",
           [](const ArmModel& a, const std::string& scheme, int n_sub, double Omega, const py::object& X_,
              const py::object& Ta_, const py::object& Tb_, double mp, double Ip, bool jacobians) -> py::object {
             const Vec X = as_vec(X_, "X"); const Vec Ta = as_vec(Ta_, "Ta"); const Vec Tb = as_vec(Tb_, "Tb");
             DiscreteMap dm = make_map(scheme, n_sub, Omega);
             DynamicsData d(a);
             Vec next(a.n_state());
             if (!jacobians) {
               interval_map(a, d, dm, X, Ta, Tb, payload(mp, Ip), next, nullptr);
               return py::cast(next);
             }
             IntervalJacobian J;
             interval_map(a, d, dm, X, Ta, Tb, payload(mp, Ip), next, &J);
             return py::make_tuple(next, J.Px, J.Pp);
           },
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("X"), py::arg("Ta"),
           py::arg("Tb"), py::arg("payload_mass"), py::arg("payload_inertia"), py::arg("jacobians") = true,
           "One interval of the discrete map; with jacobians, (X_next, Psi_x, Psi_p) where the "
           "columns of Psi_p are [T(j) (, T(j+1)), m_p, I_p].")
      .def("rollout",
           [](const ArmModel& a, const std::string& scheme, int n_sub, double Omega, const py::object& X1_,
              const py::object& T_, double mp, double Ip) {
             const Vec X1 = as_vec(X1_, "X1"); const CArray T = as_carray(T_, "T");
             DiscreteMap dm = make_map(scheme, n_sub, Omega);
             auto Tv = series_view(T, a.n_links(), "T");
             const bool linear = torque_is_linear(dm.scheme);
             const int m = static_cast<int>(Tv.cols()) - (linear ? 1 : 0);
             CArray out = new_series(m + 1, a.n_state());
             auto O = series_out(out);
             {
               py::gil_scoped_release release;
               O = rollout(a, dm, X1, Tv, payload(mp, Ip), m);
             }
             return out;
           },
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("X1"), py::arg("T"),
           py::arg("payload_mass"), py::arg("payload_inertia"),
           "Nonlinear discrete rollout: T (m or m+1, n) -> states (m+1, 2 n1).")
      .def("track_joint_path",
           [](const ArmModel& a, const std::string& scheme, int n_sub, double Omega, const py::object& X1_,
              const py::object& q_path_, const py::object& T_, double mp, double Ip) {
             const Vec X1 = as_vec(X1_, "X1");
             const CArray qp = as_carray(q_path_, "q_path"); const CArray T = as_carray(T_, "T");
             DiscreteMap dm = make_map(scheme, n_sub, Omega);
             auto Qv = series_view(qp, a.n_links(), "q_path");
             auto Tv = series_view(T, a.n_links(), "T");
             PathTracking tr;
             {
               py::gil_scoped_release release;
               tr = track_joint_path(a, dm, X1, Qv, Tv, payload(mp, Ip));
             }
             CArray T_out = new_series(tr.T.cols(), a.n_links());
             auto To = series_out(T_out);
             To = tr.T;
             CArray X_out = new_series(tr.Xs.cols(), a.n_state());
             auto Xo = series_out(X_out);
             Xo = tr.Xs;
             return py::make_tuple(T_out, X_out, tr.max_residual, tr.failed_interval);
           },
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("X1"), py::arg("q_path"), py::arg("T"),
           py::arg("payload_mass"), py::arg("payload_inertia"),
           "Discrete inverse dynamics along a joint path: q_path (m+1, n) [rad], torque guess T "
           "(m or m+1, n) [N m] -> (T, states (m+1, 2 n1), max joint residual [rad], index of the "
           "interval where Newton failed or -1).")
      .def("linearise",
           [](const ArmModel& a, const std::string& scheme, int n_sub, double Omega, const py::object& Xs_,
              const py::object& T_, double mp, double Ip, int threads) {
             const Trajectory it(a, Xs_, T_);
             DiscreteMap dm = make_map(scheme, n_sub, Omega);
             py::gil_scoped_release release;
             return linearise(a, dm, it.Xv, it.Tv, payload(mp, Ip), threads);
           },
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("states"), py::arg("T"),
           py::arg("payload_mass"), py::arg("payload_inertia"), py::arg("threads") = 0)
      .def("shoot",
           [](const ArmModel& a, const std::string& scheme, int n_sub, double Omega, const py::object& Xs_,
              const py::object& T_, double mp, double Ip, int threads) {
             const Trajectory it(a, Xs_, T_);
             DiscreteMap dm = make_map(scheme, n_sub, Omega);
             Shooting sh;
             {
               py::gil_scoped_release release;
               sh = shoot(a, dm, it.Xv, it.Tv, payload(mp, Ip), threads);
             }
             CArray F = new_series(sh.F.cols(), sh.F.rows());
             series_out(F) = sh.F;
             CArray sub = new_series(sh.sub_x.cols(), sh.sub_x.rows());
             series_out(sub) = sh.sub_x;
             return py::make_tuple(F, sub);
           },
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("states"), py::arg("T"),
           py::arg("payload_mass"), py::arg("payload_inertia"), py::arg("threads") = 0,
           "Multiple shooting from every node state: (F_j (m, 2n1), interior sub-step [z, thetadot] "
           "(m, (n1 + n)(n_sub - 1))).")
      .def("lagrangian_hessian",
           [](const ArmModel& a, const std::string& scheme, int n_sub, double Omega, const py::object& Xs_,
              const py::object& T_, double mp, double Ip, const py::object& W_, const py::object& step_, int threads) {
             const Trajectory it(a, Xs_, T_);
             const CArray W = as_carray(W_, "weights");
             const Vec step = as_vec(step_, "step");
             DiscreteMap dm = make_map(scheme, n_sub, Omega);
             auto Wv = series_view(W, W.ndim() == 2 ? W.shape(1) : 0, "weights");
             Mat H;
             {
               py::gil_scoped_release release;
               H = lagrangian_hessian(a, dm, it.Xv, it.Tv, payload(mp, Ip), Wv, step, threads);
             }
             return stack_blocks(H, static_cast<int>(H.rows()), static_cast<int>(H.rows()),
                                 static_cast<int>(H.cols() / std::max<Eigen::Index>(1, H.rows())));
           },
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("states"), py::arg("T"),
           py::arg("payload_mass"), py::arg("payload_inertia"), py::arg("weights"), py::arg("step"),
           py::arg("threads") = 0,
           "Hessian blocks (m, 2n1 + np, 2n1 + np) over [X(j), T-part, m_p, I_p] of sum_j W_j . G_j, "
           "G_j = [F_j, sub-step [z, thetadot]]; weights (m, 2n1 + (n1 + n)(n_sub - 1)), step "
           "(2n1 + np) central-difference steps.")
      .def("simulate",
           [](const ArmModel& a, const py::object& X0_, const py::object& t_, const py::object& tau_, bool linear,
              double mp, double Ip, double rtol, double atol, int samples, int stages) {
             const Vec X0 = as_vec(X0_, "X0"); const Vec t = as_vec(t_, "t"); const CArray tau = as_carray(tau_, "tau");
             auto Tv = series_view(tau, a.n_links(), "tau");
             SimulationOptions o;
             o.rtol = rtol;
             o.atol = atol;
             o.samples_per_interval = samples;
             o.extrapolation_stages = stages;
             // Ctrl-C: Python's handlers run under the GIL; a pending KeyboardInterrupt stops the run.
             o.interrupted = [] {
               py::gil_scoped_acquire gil;
               return PyErr_CheckSignals() != 0;
             };
             SimulationResult r;
             try {
               py::gil_scoped_release release;
               r = simulate(a, X0, t, Tv, linear, payload(mp, Ip), o);
             } catch (const SimulationInterrupted&) {
               throw py::error_already_set();  // the exception PyErr_CheckSignals raised
             }
             CArray X = new_series(r.X.cols(), a.n_state());
             series_out(X) = r.X;
             py::dict stats;
             stats["steps"] = r.steps;
             stats["rejected"] = r.rejected;
             stats["evaluations"] = r.evaluations;
             return py::make_tuple(r.t, X, stats);
           },
           py::arg("X0"), py::arg("t"), py::arg("tau"), py::arg("linear"), py::arg("payload_mass"),
           py::arg("payload_inertia"), py::arg("rtol"), py::arg("atol"), py::arg("samples_per_interval"),
           py::arg("extrapolation_stages") = 7);

  py::class_<Linearisation>(mod, "Linearisation")
      .def_readonly("m", &Linearisation::m)
      .def("transition",
           [](const Linearisation& l) {
             py::gil_scoped_release release;
             return transition_recursion(l);
           },
           "The condensed state-transition recursion (X0, gamma, alpha) of this linearisation.")
      .def_property_readonly("affine_terms", [](const Linearisation& l) {
        Mat psi = affine_terms(l);
        CArray out = new_series(l.m, 2 * l.n1);
        series_out(out) = psi;
        return out;
      }, "Psi_j = F_j - Psi_x X^k(j) - Psi_p p^k (m, 2n1).")
      .def_property_readonly("psi_x", [](const Linearisation& l) { return stack_blocks(l.Psi_x, 2 * l.n1, 2 * l.n1, l.m); },
                             "Psi_x,j stacked (m, 2n1, 2n1) (a copy).")
      .def_property_readonly("psi_p", [](const Linearisation& l) { return stack_blocks(l.Psi_p, 2 * l.n1, l.np(), l.m); },
                             "Psi_p,j stacked (m, 2n1, np) (a copy): columns [T(j) (, T(j+1)), m_p, I_p].")
      .def_property_readonly("next_states", [](const Linearisation& l) {
        CArray out = new_series(l.m, 2 * l.n1);
        series_out(out) = l.F;
        return out;
      }, "F_j(X(j)) (m, 2n1).");

  py::class_<Transition>(mod, "Transition")
      .def_readonly("m", &Transition::m)
      .def_property_readonly("X0", [](const Transition& t) {
        CArray out = new_series(t.m + 1, 2 * t.n1);
        series_out(out) = t.X0;
        return out;
      }, "X0(j) (m+1, 2n1).")
      .def_property_readonly("gamma_m", [](const Transition& t) {
        CArray out = new_series(t.m + 1, 2 * t.n1);
        series_out(out) = t.gamma_m;
        return out;
      }, "gamma_j (m+1, 2n1); row 0 is gamma_0 = 0.")
      .def_property_readonly("gamma_I", [](const Transition& t) {
        CArray out = new_series(t.m + 1, 2 * t.n1);
        series_out(out) = t.gamma_I;
        return out;
      })
      .def("alpha", [](const Transition& t, int j) {
        if (j < 0 || j > t.m) throw std::invalid_argument("alpha: state index must be in [0, m]");
        return t.alpha[j];
      }, py::arg("j"), "d X(j+1) / d[T(1), ..., T(c_j)] (2n1 x n c_j), 0-based state index j.")
      .def_property_readonly("nbytes", &Transition::bytes);

  py::enum_<LpForm>(mod, "LpForm").value("condensed", LpForm::Condensed).value("sparse", LpForm::Sparse);

  py::class_<LpSettings> settings(mod, "LpSettings");
  settings
      .def(py::init<>())
      .def_readwrite("form", &LpSettings::form)
      .def_readwrite("torque_limits", &LpSettings::torque_limits)
      .def_readwrite("torque_bound_both_ends", &LpSettings::torque_bound_both_ends)
      .def_readwrite("torque_bound_substeps", &LpSettings::torque_bound_substeps)
      .def_readwrite("tip_bound_substeps", &LpSettings::tip_bound_substeps)
      .def_readwrite("substep_points", &LpSettings::substep_points)
      .def_readwrite("tip_substep_points", &LpSettings::tip_substep_points)
      .def_readwrite("elastic", &LpSettings::elastic)
      .def_readwrite("rho_elastic", &LpSettings::rho_elastic)
      .def_readwrite("d_max", &LpSettings::d_max)
      .def_readwrite("polygon_sides", &LpSettings::polygon_sides)
      .def_property("slack_scale", [](const LpSettings& s) { return Vec(s.slack_scale); }, [](LpSettings& s, const py::object& v) {
        const Vec x = as_vec(v, "slack_scale");
        if (x.size() != 4) throw std::invalid_argument("slack_scale must have 4 entries");
        s.slack_scale = x;
      })
      .def_readwrite("rho", &LpSettings::rho)
      .def_readwrite("optimise_inertia", &LpSettings::optimise_inertia)
      .def_readwrite("w_I", &LpSettings::w_I)
      .def_readwrite("payload_max", &LpSettings::payload_max)
      .def_readwrite("Delta_m", &LpSettings::Delta_m)
      .def_readwrite("Delta_I", &LpSettings::Delta_I)
      .def_property("q_path", [](const LpSettings& s) { return s.q_path; }, [](LpSettings& s, const py::object& v) { s.q_path = as_mat(v, "q_path"); })
      .def_readwrite("eps_path", &LpSettings::eps_path);
  vec_field(settings, "K1", &LpSettings::K1);
  vec_field(settings, "K2", &LpSettings::K2);
  vec_field(settings, "q_lo", &LpSettings::q_lo);
  vec_field(settings, "q_hi", &LpSettings::q_hi);
  vec_field(settings, "qd_max", &LpSettings::qd_max);
  vec_field(settings, "delta_max", &LpSettings::delta_max);
  vec_field(settings, "X_final", &LpSettings::X_final);
  vec_field(settings, "final_tol", &LpSettings::final_tol);
  vec_field(settings, "Delta_T", &LpSettings::Delta_T);
  vec_field(settings, "Delta_jump", &LpSettings::Delta_jump);
  vec_field(settings, "step_cost", &LpSettings::step_cost);

  std::vector<std::string> groups;
  for (int g = 0; g < static_cast<int>(RowGroup::Count); ++g) groups.push_back(row_group_name(static_cast<RowGroup>(g)));
  mod.attr("ROW_GROUPS") = groups;
  mod.attr("ELASTIC_COLUMNS") = kElasticColumns;

  mod.def("assemble_lp",
          [](const ArmModel& a, const Linearisation& lin, const LpSettings& s, const Transition* tr) {
            LpData lp;
            {
              py::gil_scoped_release release;
              lp = assemble_lp(a, lin, s, tr);
            }
            const auto nnz = lp.A.nonZeros();
            py::array_t<int> start(lp.n_col + 1), index(nnz);
            py::array_t<double> value(nnz);
            std::copy(lp.A.outerIndexPtr(), lp.A.outerIndexPtr() + lp.n_col + 1, start.mutable_data());
            std::copy(lp.A.innerIndexPtr(), lp.A.innerIndexPtr() + nnz, index.mutable_data());
            std::copy(lp.A.valuePtr(), lp.A.valuePtr() + nnz, value.mutable_data());
            py::dict d;
            d["n_col"] = lp.n_col;
            d["n_row"] = lp.n_row;
            d["cost"] = lp.cost;
            d["col_lower"] = lp.col_lower;
            d["col_upper"] = lp.col_upper;
            d["row_lower"] = lp.row_lower;
            d["row_upper"] = lp.row_upper;
            d["a_start"] = start;
            d["a_index"] = index;
            d["a_value"] = value;
            d["row_group"] = py::array_t<int>(lp.row_group.size(), lp.row_group.data());
            d["col_mp"] = lp.col_mp;
            d["col_Ip"] = lp.col_Ip;
            d["col_T"] = lp.col_T;
            d["col_zeta"] = lp.col_zeta;
            d["col_X"] = lp.col_X;
            d["col_elastic"] = lp.col_elastic;
            d["col_step"] = lp.col_step;
            d["torque_nodes"] = lp.torque_nodes;
            {
              const auto& C = lp.curvature;
              const auto cn = C.nonZeros();
              py::array_t<int> cs(C.outerSize() + 1), ci(cn);
              py::array_t<double> cv(cn);
              std::copy(C.outerIndexPtr(), C.outerIndexPtr() + C.outerSize() + 1, cs.mutable_data());
              std::copy(C.innerIndexPtr(), C.innerIndexPtr() + cn, ci.mutable_data());
              std::copy(C.valuePtr(), C.valuePtr() + cn, cv.mutable_data());
              d["curvature_shape"] = py::make_tuple(C.rows(), C.cols());
              d["curvature_start"] = cs;
              d["curvature_index"] = ci;
              d["curvature_value"] = cv;
            }
            return d;
          },
          py::arg("arm"), py::arg("linearisation"), py::arg("settings"), py::arg("transition") = nullptr,
          "Assemble the LP of one ILP iteration as column-wise sparse arrays (HiGHS layout).");
}
