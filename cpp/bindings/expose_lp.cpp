// The LP of one ILP iteration: LpForm, LpSettings, the row groups and assemble_lp (a dict of
// column-wise sparse arrays in the HiGHS layout).
#include "common.hpp"

#include <algorithm>

#include "flexdlcc/lp_assembly.hpp"
#include "flexdlcc/transition.hpp"

namespace flexdlcc::bindings {

namespace {

// Compressed column storage as (start, index, value) arrays.
struct CscArrays {
  py::array_t<int> start, index;
  py::array_t<double> value;
  explicit CscArrays(const Eigen::SparseMatrix<double, Eigen::ColMajor, int>& C)
      : start(C.outerSize() + 1), index(C.nonZeros()), value(C.nonZeros()) {
    std::copy(C.outerIndexPtr(), C.outerIndexPtr() + C.outerSize() + 1, start.mutable_data());
    std::copy(C.innerIndexPtr(), C.innerIndexPtr() + C.nonZeros(), index.mutable_data());
    std::copy(C.valuePtr(), C.valuePtr() + C.nonZeros(), value.mutable_data());
  }
};

}  // namespace

void expose_lp(py::module_& mod) {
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
            const CscArrays A(lp.A);
            py::dict d;
            put_fields(d, lp, field("n_col", &LpData::n_col), field("n_row", &LpData::n_row),
                       field("cost", &LpData::cost), field("col_lower", &LpData::col_lower),
                       field("col_upper", &LpData::col_upper), field("row_lower", &LpData::row_lower),
                       field("row_upper", &LpData::row_upper));
            d["a_start"] = A.start;
            d["a_index"] = A.index;
            d["a_value"] = A.value;
            d["row_group"] = py::array_t<int>(lp.row_group.size(), lp.row_group.data());
            put_fields(d, lp, field("col_mp", &LpData::col_mp), field("col_Ip", &LpData::col_Ip),
                       field("col_T", &LpData::col_T), field("col_zeta", &LpData::col_zeta),
                       field("col_X", &LpData::col_X), field("col_elastic", &LpData::col_elastic),
                       field("col_step", &LpData::col_step), field("torque_nodes", &LpData::torque_nodes));
            const CscArrays C(lp.curvature);
            d["curvature_shape"] = py::make_tuple(lp.curvature.rows(), lp.curvature.cols());
            d["curvature_start"] = C.start;
            d["curvature_index"] = C.index;
            d["curvature_value"] = C.value;
            return d;
          },
          py::arg("arm"), py::arg("linearisation"), py::arg("settings"), py::arg("transition") = nullptr,
          "Assemble the LP of one ILP iteration as column-wise sparse arrays (HiGHS layout).");
}

}  // namespace flexdlcc::bindings
