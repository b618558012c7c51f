// The discrete map: the DiscreteMap (scheme, n_sub, Omega) and the core's functions of
// (model, map, ...): one interval, rollouts, path tracking, linearisation; the Linearisation
// and Transition results; and the second-order building blocks measured by
// bench/second_order_probe.py (in _core.bench).
#include "common.hpp"

#include "flexdlcc/hessian.hpp"
#include "flexdlcc/transition.hpp"

namespace flexdlcc::bindings {

namespace {

// Binds name(model, map, states (m+1, 2n1), T (m or m+1, n), payload_mass, payload_inertia,
// threads = 0): run(model, map, X, T, payload, threads) with the GIL released, then convert.
template <class Run, class Convert>
void def_along_trajectory(py::module_& m, const char* name, Run run, Convert convert, const char* doc) {
  m.def(name,
        [run, convert](const ArmModel& a, const DiscreteMap& dm, const py::object& Xs_, const py::object& T_,
                       double mp, double Ip, int threads) {
          const Trajectory it(a, Xs_, T_);
          return convert(without_gil([&] { return run(a, dm, it.Xv, it.Tv, payload(mp, Ip), threads); }));
        },
        py::arg("model"), py::arg("map"), py::arg("states"), py::arg("T"), py::arg("payload_mass"),
        py::arg("payload_inertia"), py::arg("threads") = 0, doc);
}

}  // namespace

void expose_discretisation(py::module_& mod, py::module_& bench) {
  py::class_<DiscreteMap>(mod, "DiscreteMap",
                          "The discrete map of one interval: scheme ('euler', 'trapezoid', 'rk4', 'gauss2', "
                          "'radau3'), n_sub "
                          "sub-steps, interval length Omega [s], torque 'hold' (T(j) over the interval) or "
                          "'linear' (from node T(j) to T(j+1); the trapezoid scheme is always linear).")
      .def(py::init([](const std::string& scheme, int n_sub, double Omega, const std::string& torque) {
             DiscreteMap dm;
             dm.scheme = scheme_from_string(scheme);
             dm.n_sub = n_sub;
             dm.Omega = Omega;
             if (torque == "linear")
               dm.torque = TorqueShape::Linear;
             else if (torque == "hold" && dm.scheme == Scheme::Trapezoid)
               throw std::invalid_argument(
                   "torque 'hold' is not possible with scheme 'trapezoid' (linear between nodes)");
             else if (torque != "hold" && !torque.empty())
               throw std::invalid_argument("torque must be 'hold' or 'linear', got '" + torque + "'");
             dm.validate();
             return dm;
           }),
           py::arg("scheme"), py::arg("n_sub"), py::arg("Omega"), py::arg("torque") = "",
           "torque '' : the scheme's own (linear for trapezoid, hold otherwise).")
      .def_property_readonly("scheme", [](const DiscreteMap& dm) { return scheme_name(dm.scheme); })
      .def_readonly("n_sub", &DiscreteMap::n_sub)
      .def_readonly("Omega", &DiscreteMap::Omega, "interval length [s]")
      .def_property_readonly("linear_torque", &DiscreteMap::linear_torque,
                             "True: torques are nodes T(1..m+1), linear between; False: held T(1..m).")
      .def("torque_params", &DiscreteMap::torque_params, py::arg("n"),
           "Torque parameters of one interval of an arm with n joints: n (held) or 2n (linear).")
      .def("__repr__", [](const DiscreteMap& dm) {
        return "DiscreteMap('" + scheme_name(dm.scheme) + "', n_sub=" + std::to_string(dm.n_sub) +
               ", Omega=" + py::str(py::float_(dm.Omega)).cast<std::string>() + ", torque='" +
               (dm.linear_torque() ? "linear" : "hold") + "')";
      });

  mod.def("butcher_tableau",
          [](const std::string& scheme) {
            const ButcherTableau& t = butcher_tableau(scheme_from_string(scheme));
            return py::make_tuple(Mat(t.A), Vec(t.b), Vec(t.c));
          },
          py::arg("scheme"),
          "(A, b, c) of a collocation scheme ('gauss2', 'radau3'): stages K_i = f(Y + h sum_j a_ij K_j, "
          "tau(t + c_i h)), Y+ = Y + h sum_i b_i K_i.");
  mod.def("max_natural_frequency",
          convert_call(+[](const ArmModel& a, const Vec& z, double mp, double Ip) {
            return max_natural_frequency(a, z, payload(mp, Ip)); }, "z"),
          py::arg("model"), py::arg("z"), py::arg("payload_mass"), py::arg("payload_inertia"));
  mod.def("interval_map",
          convert_call(+[](const ArmModel& a, DynamicsData& d, const DiscreteMap& dm, const Vec& X,
                           const Vec& Ta, const Vec& Tb, double mp, double Ip, bool jacobians) -> py::object {
            check_data(a, d);
            Vec next(a.n_state());
            if (!jacobians) {
              interval_map(a, d, dm, X, Ta, Tb, payload(mp, Ip), next, nullptr);
              return py::cast(next);
            }
            IntervalJacobian J;
            interval_map(a, d, dm, X, Ta, Tb, payload(mp, Ip), next, &J);
            return py::make_tuple(next, J.Px, J.Pp);
          }, "X", "Ta", "Tb"),
          py::arg("model"), py::arg("data"), py::arg("map"), py::arg("X"), py::arg("Ta"), py::arg("Tb"),
          py::arg("payload_mass"), py::arg("payload_inertia"), py::arg("jacobians") = true,
          "One interval of the discrete map; with jacobians, (X_next, Psi_x, Psi_p) where the "
          "columns of Psi_p are [T(j) (, T(j+1)), m_p, I_p].");
  mod.def("rollout",
          convert_call(+[](const ArmModel& a, const DiscreteMap& dm, const Vec& X1, const py::object& T_, double mp,
                           double Ip) {
            const TorqueSeries T(a, T_, dm);
            CArray out = new_series(T.m + 1, a.n_state());
            auto O = series_out(out);
            O = without_gil([&] { return rollout(a, dm, X1, T.Tv, payload(mp, Ip), T.m); });
            return out;
          }, "X1"),
          py::arg("model"), py::arg("map"), py::arg("X1"), py::arg("T"), py::arg("payload_mass"),
          py::arg("payload_inertia"), "Nonlinear discrete rollout: T (m or m+1, n) -> states (m+1, 2 n1).");
  mod.def("rollout_values",
          convert_call(+[](const ArmModel& a, const DiscreteMap& dm, const Vec& X1, const py::object& T_, double mp,
                           double Ip) {
            const TorqueSeries T(a, T_, dm);
            Linearisation lin = without_gil([&] { return rollout_values(a, dm, X1, T.Tv, payload(mp, Ip), T.m); });
            CArray states = to_series(lin.Xs);
            return py::make_tuple(states, std::move(lin));
          }, "X1"),
          py::arg("model"), py::arg("map"), py::arg("X1"), py::arg("T"), py::arg("payload_mass"),
          py::arg("payload_inertia"),
          "The rollout (states (m+1, 2 n1), as `rollout`) and its values as a Linearisation without "
          "derivatives (has_jacobians False): assembled, its rows are the constraint values there.");
  mod.def("track_joint_path",
          convert_call(+[](const ArmModel& a, const DiscreteMap& dm, const Vec& X1, const py::object& q_path_,
                           const py::object& T_, double mp, double Ip) {
            const CArray qp = as_carray(q_path_, "q_path"); const CArray T = as_carray(T_, "T");
            auto Qv = series_view(qp, a.n_links(), "q_path");
            auto Tv = series_view(T, a.n_links(), "T");
            const PathTracking tr = without_gil([&] { return track_joint_path(a, dm, X1, Qv, Tv, payload(mp, Ip)); });
            return py::make_tuple(to_series(tr.T), to_series(tr.Xs), tr.max_residual, tr.failed_interval);
          }, "X1"),
          py::arg("model"), py::arg("map"), py::arg("X1"), py::arg("q_path"), py::arg("T"), py::arg("payload_mass"),
          py::arg("payload_inertia"),
          "Discrete inverse dynamics along a joint path: q_path (m+1, n) [rad], torque guess T "
          "(m or m+1, n) [N m] -> (T, states (m+1, 2 n1), max joint residual [rad], index of the "
          "interval where Newton failed or -1).");
  def_along_trajectory(
      mod, "linearise",
      [](const ArmModel& a, const DiscreteMap& dm, const ConstMap& X, const ConstMap& T, const Payload& pl,
         int threads) { return linearise(a, dm, X, T, pl, threads); },
      [](Linearisation&& lin) { return std::move(lin); },
      "The discrete map linearised about the trajectory states (m+1, 2 n1), torques T (m or m+1, n) "
      "(0 threads: one per core).");
  def_along_trajectory(
      bench, "shoot",
      [](const ArmModel& a, const DiscreteMap& dm, const ConstMap& X, const ConstMap& T, const Payload& pl,
         int threads) { return shoot(a, dm, X, T, pl, threads); },
      [](Shooting&& sh) { return py::make_tuple(to_series(sh.F), to_series(sh.sub_x)); },
      "Multiple shooting from every node state: (F_j (m, 2n1), interior sub-step "
      "[z, thetadot] (m, (n1 + n)(n_sub - 1))).");
  bench.def("lagrangian_hessian",
            [](const ArmModel& a, const DiscreteMap& dm, const py::object& Xs_, const py::object& T_, double mp,
               double Ip, const py::object& W_, const py::object& step_, int threads) {
              const Trajectory it(a, Xs_, T_);
              const CArray W = as_carray(W_, "weights");
              const Vec step = as_vec(step_, "step");
              auto Wv = series_view(W, W.ndim() == 2 ? W.shape(1) : 0, "weights");
              const Mat H = without_gil(
                  [&] { return lagrangian_hessian(a, dm, it.Xv, it.Tv, payload(mp, Ip), Wv, step, threads); });
              return stack_blocks(H, static_cast<int>(H.rows()), static_cast<int>(H.rows()),
                                  static_cast<int>(H.cols() / std::max<Eigen::Index>(1, H.rows())));
            },
            py::arg("model"), py::arg("map"), py::arg("states"), py::arg("T"), py::arg("payload_mass"),
            py::arg("payload_inertia"), py::arg("weights"), py::arg("step"), py::arg("threads") = 0,
            "Hessian blocks (m, 2n1 + np, 2n1 + np) over [X(j), T-part, m_p, I_p] of sum_j W_j . G_j, "
            "G_j = [F_j, sub-step [z, thetadot]]; weights (m, 2n1 + (n1 + n)(n_sub - 1)), step "
            "(2n1 + np) central-difference steps.");

  py::class_<Linearisation>(mod, "Linearisation")
      .def_readonly("m", &Linearisation::m)
      .def_readonly("has_jacobians", &Linearisation::has_jacobians,
                    "False for rollout_values: the values of a linearisation, every Jacobian zero.")
      .def("transition",
           [](const Linearisation& l) { return without_gil([&] { return transition_recursion(l); }); },
           "The condensed state-transition recursion (X0, gamma, alpha) of this linearisation.")
      .def_property_readonly("affine_terms", [](const Linearisation& l) { return to_series(affine_terms(l)); },
                             "Psi_j = F_j - Psi_x X^k(j) - Psi_p p^k (m, 2n1).")
      .def_property_readonly("psi_x", [](const Linearisation& l) { return stack_blocks(l.Psi_x, 2 * l.n1, 2 * l.n1, l.m); },
                             "Psi_x,j stacked (m, 2n1, 2n1) (a copy).")
      .def_property_readonly("psi_p", [](const Linearisation& l) { return stack_blocks(l.Psi_p, 2 * l.n1, l.np(), l.m); },
                             "Psi_p,j stacked (m, 2n1, np) (a copy): columns [T(j) (, T(j+1)), m_p, I_p].")
      .def_property_readonly("next_states", [](const Linearisation& l) { return to_series(l.F); }, "F_j(X(j)) (m, 2n1).")
      .def_property_readonly("substep_values", [](const Linearisation& l) { return to_series(l.sub_x); },
                             "The interior sub-steps' [z, thetadot] (m, (n_sub - 1) (n1 + n)): row j holds interval "
                             "j's sub-steps 1 .. n_sub - 1 one after the other (a copy; reshape to (m, n_sub - 1, n1 + n)).");

  py::class_<Transition>(mod, "Transition")
      .def_readonly("m", &Transition::m)
      .def_property_readonly("X0", [](const Transition& t) { return to_series(t.X0); }, "X0(j) (m+1, 2n1).")
      .def_property_readonly("gamma_m", [](const Transition& t) { return to_series(t.gamma_m); },
                             "gamma_j (m+1, 2n1); row 0 is gamma_0 = 0.")
      .def_property_readonly("gamma_I", [](const Transition& t) { return to_series(t.gamma_I); })
      .def("alpha", [](const Transition& t, int j) {
        if (j < 0 || j > t.m) throw std::invalid_argument("alpha: state index must be in [0, m]");
        return t.alpha[j];
      }, py::arg("j"), "d X(j+1) / d[T(1), ..., T(c_j)] (2n1 x n c_j), 0-based state index j.")
      .def_property_readonly("nbytes", &Transition::bytes);
}

}  // namespace flexdlcc::bindings
