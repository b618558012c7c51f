// The model: LinkParams and ArmParams (the parameter structs), ArmModel built from them with
// its sizes, modal constants and mode shapes, and DynamicsData (the workspace of the dynamics).
#include "common.hpp"

namespace flexdlcc::bindings {

namespace {

Vec2 gravity_of(const py::object& v) {
  const Vec g = as_vec(v, "gravity");
  if (g.size() != 2) throw std::invalid_argument("gravity must have 2 entries, got " + std::to_string(g.size()));
  return g;
}

}  // namespace

void expose_model(py::module_& mod, py::class_<ArmModel>& arm) {
  mod.attr("MAX_MODES_PER_LINK") = kMaxModesPerLink;
  mod.def("clamped_free_root", &clamped_free_root, py::arg("k"),
          "k-th root beta_k L of 1 + cos(x) cosh(x) = 0 (k >= 1).");
  mod.def("clamped_mass_root", &clamped_mass_root, py::arg("k"), py::arg("mass_ratio"), py::arg("inertia_ratio") = 0.0,
          "k-th root beta_k L (k >= 1) of a link clamped at its root carrying a rigid body at its tip of\n"
          "mass ratio M_t / (mu L) and inertia ratio J_t / (mu L^3); both 0: clamped_free_root(k).");

  py::class_<LinkParams>(mod, "LinkParams", "One link's parameters (SI units); checked by ArmModel.")
      .def(py::init([](double length, double mu, double EI, int modes, double hub_mass, double hub_inertia,
                       double damping, double shape_tip_mass, double shape_tip_inertia) {
             return LinkParams{length, mu, EI, modes, hub_mass, hub_inertia, damping, shape_tip_mass, shape_tip_inertia};
           }),
           py::arg("length"), py::arg("mass_per_length"), py::arg("EI"), py::arg("modes"),
           py::arg("hub_mass") = 0.0, py::arg("hub_inertia") = 0.0, py::arg("damping_ratio") = 0.0,
           py::arg("shape_tip_mass") = 0.0, py::arg("shape_tip_inertia") = 0.0)
      .def_readwrite("length", &LinkParams::length, "L_i [m]")
      .def_readwrite("mass_per_length", &LinkParams::mass_per_length, "mu_i [kg/m]")
      .def_readwrite("EI", &LinkParams::EI, "bending stiffness [N m^2]")
      .def_readwrite("modes", &LinkParams::modes, "modes N_i")
      .def_readwrite("hub_mass", &LinkParams::hub_mass, "m_h,i [kg] at joint i")
      .def_readwrite("hub_inertia", &LinkParams::hub_inertia, "J_h,i [kg m^2]")
      .def_readwrite("damping_ratio", &LinkParams::damping_ratio, "modal damping ratio z_i")
      .def_readwrite("shape_tip_mass", &LinkParams::shape_tip_mass,
                     "M_t [kg]: tip mass the mode shapes are computed with (0 and 0: clamped-free)")
      .def_readwrite("shape_tip_inertia", &LinkParams::shape_tip_inertia,
                     "J_t [kg m^2]: tip inertia the mode shapes are computed with");

  py::class_<ArmParams>(mod, "ArmParams", "The arm's parameters: links from the base out, tip body, gravity.")
      .def(py::init([](const std::vector<LinkParams>& links, double tip_mass, double tip_inertia,
                       const py::object& gravity) {
             ArmParams p;
             p.links = links;
             p.tip_mass = tip_mass;
             p.tip_inertia = tip_inertia;
             p.gravity = gravity_of(gravity);
             return p;
           }),
           py::arg("links"), py::arg("tip_mass") = 0.0, py::arg("tip_inertia") = 0.0,
           py::arg("gravity") = Vec::Zero(2))
      .def_readwrite("links", &ArmParams::links)
      .def_readwrite("tip_mass", &ArmParams::tip_mass, "m_e [kg]")
      .def_readwrite("tip_inertia", &ArmParams::tip_inertia, "I_e [kg m^2]")
      .def_property(
          "gravity", [](const ArmParams& p) { return Vec(p.gravity); },
          [](ArmParams& p, const py::object& v) { p.gravity = gravity_of(v); }, "g [m/s^2], in the plane of motion");

  arm.def(py::init<const ArmParams&>(), py::arg("params"))
      .def_property_readonly("n_links", &ArmModel::n_links)
      .def_property_readonly("n_coordinates", &ArmModel::n_coordinates)
      .def_property_readonly("n_state", &ArmModel::n_state)
      .def("create_data", [](const ArmModel& a) { return DynamicsData(a); },
           "A workspace for the dynamics of this model (DynamicsData).")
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
