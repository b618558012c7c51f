// ArmModel: construction from the link parameters, sizes, modal constants and mode shapes.
#include "common.hpp"

namespace flexdlcc::bindings {

void expose_model(py::module_& mod, py::class_<ArmModel>& arm) {
  mod.attr("MAX_MODES_PER_LINK") = kMaxModesPerLink;
  mod.def("clamped_free_root", &clamped_free_root, py::arg("k"),
          "k-th root beta_k L of 1 + cos(x) cosh(x) = 0 (k >= 1).");

  arm.def(py::init([](const std::vector<double>& length, const std::vector<double>& mu,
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
             put_fields(d, l, field("mass", &LinkModel::mass), field("Sx", &LinkModel::Sx),
                        field("Ixx", &LinkModel::Ixx), field("S", &LinkModel::S), field("Sxk", &LinkModel::Sxk),
                        field("Mphi", &LinkModel::Mphi), field("K", &LinkModel::K),
                        field("tip_slope", &LinkModel::tip_slope), field("omega", &LinkModel::omega),
                        field("damping", &LinkModel::damping), field("first_mode", &LinkModel::first_mode));
             return d;
           },
           py::arg("i"), "Modal integrals of link i (SI units).")
      .def("mode_shape",
           convert_call(+[](const ArmModel& a, int i, int k, const Vec& x) {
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
           }, "x"),
           py::arg("i"), py::arg("k"), py::arg("x"),
           "phi, phi', phi'' of mode k of link i at abscissae x (columns).");
}

}  // namespace flexdlcc::bindings
