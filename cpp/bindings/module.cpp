// flexdlcc._core: the pybind11 module. Each expose_*.cpp binds one part of the core; this file
// only creates the module, the ArmModel class and the _core.bench submodule, and calls them.
// The core's free functions stay free functions of (model[, data], ...), as in the C++.
// The order matters for the signatures in docstrings: a type appears by its Python name only
// in functions bound after it.
#include "common.hpp"

namespace py = pybind11;
using namespace flexdlcc::bindings;

PYBIND11_MODULE(_core, mod) {
  mod.doc() = "flexdlcc C++ core: flexible-arm dynamics, discrete maps, ILP assembly";
  py::module_ bench = mod.def_submodule(
      "bench", "Entry points used only by the benchmarks and probes in bench/ (and their tests).");

  py::class_<flexdlcc::ArmModel> arm(mod, "ArmModel");
  expose_model(mod, arm);
  expose_dynamics(mod, bench);
  expose_discretisation(mod, bench);
  expose_simulation(mod);
  expose_lp(mod);
}
