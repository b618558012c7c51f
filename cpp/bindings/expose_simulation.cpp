// simulate(model, ...): the continuous-time reference simulation (extrapolation integrator).
#include "common.hpp"

#include "flexdlcc/simulation.hpp"

namespace flexdlcc::bindings {

void expose_simulation(py::module_& mod) {
  mod.def("simulate",
          convert_call(+[](const ArmModel& a, const Vec& X0, const Vec& t, const py::object& tau_, bool linear,
                           double mp, double Ip, double rtol, double atol, int samples, int stages,
                           const Vec& stall_torque, const Vec& speed_slope) {
            const CArray tau = as_carray(tau_, "tau");
            auto Tv = series_view(tau, a.n_links(), "tau");
            SimulationOptions o;
            o.rtol = rtol;
            o.atol = atol;
            o.samples_per_interval = samples;
            o.extrapolation_stages = stages;
            o.stall_torque = stall_torque;  // empty: the motors do not saturate
            o.speed_slope = speed_slope;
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
            py::dict stats;
            stats["steps"] = r.steps;
            stats["rejected"] = r.rejected;
            stats["evaluations"] = r.evaluations;
            return py::make_tuple(r.t, to_series(r.X), stats);
          }, "X0", "t", "stall_torque", "speed_slope"),
          py::arg("model"), py::arg("X0"), py::arg("t"), py::arg("tau"), py::arg("linear"), py::arg("payload_mass"),
          py::arg("payload_inertia"), py::arg("rtol"), py::arg("atol"), py::arg("samples_per_interval"),
          py::arg("extrapolation_stages") = 7, py::arg("stall_torque") = Vec(), py::arg("speed_slope") = Vec());
}

}  // namespace flexdlcc::bindings
