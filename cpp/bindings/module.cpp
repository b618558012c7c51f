// flexdlcc._core: the pybind11 module. Each expose_*.cpp binds one part of the core; this file
// only creates the module and the ArmModel class, and calls them.
// The order matters for the signatures in docstrings: a type appears by its Python name only
// in functions bound after it.
#include "common.hpp"

namespace py = pybind11;
using namespace flexdlcc::bindings;

PYBIND11_MODULE(_core, mod) {
  mod.doc() = "flexdlcc C++ core: flexible-arm dynamics, discrete maps, ILP assembly";

  py::class_<flexdlcc::ArmModel> arm(mod, "ArmModel");
  expose_model(mod, arm);
  expose_dynamics(arm);
  expose_discretisation_methods(arm);
  expose_simulation(arm);
  expose_discretisation_types(mod);
  expose_lp(mod);
}
