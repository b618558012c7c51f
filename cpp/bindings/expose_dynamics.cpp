// The dynamics as the core's free functions of (model[, data], ...): mass matrix, inverse
// dynamics, f = X', its Jacobians, energies and kinematics; the DynamicsData workspace; and
// the batched f for timing (in _core.bench).
#include "common.hpp"

namespace flexdlcc::bindings {

void expose_dynamics(py::module_& mod, py::module_& bench) {
  py::class_<DynamicsData>(mod, "DynamicsData",
                           "Workspace of the dynamics of one ArmModel (mass matrix, its factor, bias "
                           "forces); one per thread, reused across calls.")
      .def(py::init<const ArmModel&>(), py::arg("model"));

  mod.def("mass_matrix",
          convert_call(+[](const ArmModel& a, const Vec& z, double mp, double Ip) {
            Mat M(a.n_coordinates(), a.n_coordinates());
            mass_matrix(a, z, payload(mp, Ip), M);
            return M;
          }, "z"),
          py::arg("model"), py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"));
  mod.def("inverse_dynamics",
          convert_call(+[](const ArmModel& a, const Vec& z, const Vec& zd, const Vec& zdd, double mp, double Ip) {
            Vec Q(a.n_coordinates());
            inverse_dynamics(a, z, zd, zdd, payload(mp, Ip), Q);
            return Q;
          }, "z", "zd", "zdd"),
          py::arg("model"), py::arg("z"), py::arg("zdot"), py::arg("zddot"), py::arg("payload_mass"),
          py::arg("payload_inertia"));
  mod.def("static_stiffness",
          convert_call(+[](const ArmModel& a, const Vec& z, double mp, double Ip) {
            Mat K(a.n_coordinates(), a.n_coordinates());
            static_stiffness(a, z, payload(mp, Ip), K);
            return K;
          }, "z"),
          py::arg("model"), py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"));
  mod.def("state_derivative",
          convert_call(+[](const ArmModel& a, DynamicsData& d, const Vec& X, const Vec& tau, double mp, double Ip) {
            check_data(a, d);
            Vec Xd(a.n_state());
            state_derivative(a, d, X, tau, payload(mp, Ip), Xd);
            return Xd;
          }, "X", "tau"),
          py::arg("model"), py::arg("data"), py::arg("X"), py::arg("tau"), py::arg("payload_mass"),
          py::arg("payload_inertia"));
  mod.def("state_derivative_jacobians",
          convert_call(+[](const ArmModel& a, DynamicsData& d, const Vec& X, const Vec& tau, double mp, double Ip) {
            check_data(a, d);
            const int ns = a.n_state(), n = a.n_links();
            Vec Xd(ns), fm(ns), fI(ns);
            Mat fX(ns, ns), fT(ns, n);
            state_derivative_jacobians(a, d, X, tau, payload(mp, Ip), Xd, fX, fT, fm, fI);
            return py::make_tuple(Xd, fX, fT, fm, fI);
          }, "X", "tau"),
          py::arg("model"), py::arg("data"), py::arg("X"), py::arg("tau"), py::arg("payload_mass"),
          py::arg("payload_inertia"));
  mod.def("kinetic_energy",
          convert_call(+[](const ArmModel& a, const Vec& X, double mp, double Ip) {
            return kinetic_energy(a, X, payload(mp, Ip)); }, "X"),
          py::arg("model"), py::arg("X"), py::arg("payload_mass"), py::arg("payload_inertia"));
  mod.def("potential_energy",
          convert_call(+[](const ArmModel& a, const Vec& z, double mp, double Ip) {
            return potential_energy(a, z, payload(mp, Ip)); }, "z"),
          py::arg("model"), py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"));
  mod.def("joint_positions",
          convert_call(+[](const ArmModel& a, const Vec& z) { return Mat(joint_positions(a, z).transpose()); }, "z"),
          py::arg("model"), py::arg("z"));
  mod.def("tip_jacobian", convert_call(+[](const ArmModel& a, const Vec& z) { return tip_jacobian(a, z); }, "z"),
          py::arg("model"), py::arg("z"));
  mod.def("tip_angle", convert_call(+[](const ArmModel& a, const Vec& z) { return tip_angle(a, z); }, "z"),
          py::arg("model"), py::arg("z"));
  mod.def("tip_deviation",
          convert_call(+[](const ArmModel& a, const Vec& z) {
            Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, a.n_coordinates());
            Vec2 d = tip_deviation(a, z, J);
            return py::make_tuple(d, Mat(J));
          }, "z"),
          py::arg("model"), py::arg("z"));
  mod.def("tip_paths",
          [](const ArmModel& a, const py::object& X_) {
            const CArray X = as_carray(X_, "X");
            auto Xv = series_view(X, a.n_state(), "X");
            const int n1 = a.n_coordinates();
            CArray tip = new_series(Xv.cols(), 2), rigid = new_series(Xv.cols(), 2);
            auto T = series_out(tip), R = series_out(rigid);
            Eigen::Matrix<double, 2, Eigen::Dynamic> J(2, n1);
            for (Eigen::Index k = 0; k < Xv.cols(); ++k) {
              Vec z = Xv.col(k).head(n1);
              Vec2 d = tip_deviation(a, z, J);
              T.col(k) = tip_position(a, z);
               R.col(k) = T.col(k) - d;
            }
            require_finite_output(T, "tip_paths");
            require_finite_output(R, "tip_paths");
            return py::make_tuple(tip, rigid);
          },
          py::arg("model"), py::arg("X"),
          "Tip positions (K, 2) and rigid-pose tip positions (K, 2) along states X (K, 2 n1).");
  mod.def("link_shape",
          convert_call(+[](const ArmModel& a, const Vec& z, int samples) {
            return Mat(link_shape(a, z, samples).transpose()); }, "z"),
          py::arg("model"), py::arg("z"), py::arg("samples_per_link"));

  bench.def("state_derivative_batch",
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
            py::arg("model"), py::arg("X"), py::arg("tau"), py::arg("payload_mass"), py::arg("payload_inertia"),
           py::arg("jacobians") = false,
            "f of arm at K states (rows of X, tau); with jacobians=True also evaluates (and discards) "
            "the exact Jacobians, for timing.");
}

}  // namespace flexdlcc::bindings
