// The LP of one ILP iteration: LpForm, LpSettings, the row groups, LpData (its arrays as
// read-only views, the column layout and its helpers) and assemble_lp.
#include "common.hpp"

#include <algorithm>

#include "flexdlcc/lp_assembly.hpp"
#include "flexdlcc/transition.hpp"

namespace flexdlcc::bindings {

namespace {

using Sparse = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

// scipy.sparse.csc_matrix over the compressed arrays of C, owned by `owner` (no copy).
py::object csc_view(const Sparse& C, py::handle owner) {
  static const py::object csc = py::module_::import("scipy.sparse").attr("csc_matrix");
  return csc(py::make_tuple(readonly_view(C.valuePtr(), C.nonZeros(), owner),
                            readonly_view(C.innerIndexPtr(), C.nonZeros(), owner),
                            readonly_view(C.outerIndexPtr(), C.outerSize() + 1, owner)),
             py::make_tuple(C.rows(), C.cols()));
}

// A bound member vector as a read-only view into the LpData.
template <class V>
auto vec_view(V LpData::*member) {
  return [member](const py::object& self) {
    const V& v = self.cast<const LpData&>().*member;
    return readonly_view(v.data(), static_cast<py::ssize_t>(v.size()), self);
  };
}

// x must hold one value per LP column.
Eigen::Map<const Vec> columns(const LpData& lp, const CArray& x) {
  if (x.ndim() != 1 || x.shape(0) != lp.n_col)
    throw std::invalid_argument("x must have shape (" + std::to_string(lp.n_col) + ",), the LP's columns");
  return Eigen::Map<const Vec>(x.data(), lp.n_col);
}

// A replacement bound vector: None keeps `old`; otherwise a finite-or-infinite vector of old's size.
Vec replaced(const py::object& v, const Vec& old, const char* name) {
  if (v.is_none()) return old;
  Vec x = as_vec(v, name);
  if (x.size() != old.size())
    throw std::invalid_argument(std::string(name) + " must have " + std::to_string(old.size()) + " entries, got " +
                                std::to_string(x.size()));
  if (x.array().isNaN().any()) throw std::invalid_argument(std::string(name) + " must not contain NaN");
  return x;
}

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
  vec_field(settings, "final_weight", &LpSettings::final_weight);
  vec_field(settings, "Delta_T", &LpSettings::Delta_T);
  vec_field(settings, "Delta_jump", &LpSettings::Delta_jump);
  vec_field(settings, "step_cost", &LpSettings::step_cost);

  std::vector<std::string> groups;
  for (int g = 0; g < static_cast<int>(RowGroup::Count); ++g) groups.push_back(row_group_name(static_cast<RowGroup>(g)));
  mod.attr("ROW_GROUPS") = groups;
  mod.attr("ELASTIC_COLUMNS") = kElasticColumns;

  py::class_<LpData>(mod, "LpData",
                     "The LP of one ILP iteration: min cost . x subject to row_lower <= A x <= row_upper, "
                     "col_lower <= x <= col_upper. Arrays are read-only views into the assembled LP. Column "
                     "layout: [m_p, I_p, T (torque_nodes x n, node-major), zeta (4), X(2..m+1) (sparse form), "
                     "elastic slacks, torque-step magnitudes]; an absent block's start is -1.")
      .def(py::init<const LpData&>(), py::arg("other"), "A copy.")
      .def_readonly("n_col", &LpData::n_col)
      .def_readonly("n_row", &LpData::n_row)
      .def_readonly("col_mp", &LpData::col_mp)
      .def_readonly("col_Ip", &LpData::col_Ip)
      .def_readonly("col_T", &LpData::col_T)
      .def_readonly("col_zeta", &LpData::col_zeta)
      .def_readonly("col_X", &LpData::col_X)
      .def_readonly("col_elastic", &LpData::col_elastic)
      .def_readonly("col_step", &LpData::col_step)
      .def_readonly("torque_nodes", &LpData::torque_nodes)
      .def_property_readonly("cost", vec_view(&LpData::cost))
      .def_property_readonly("col_lower", vec_view(&LpData::col_lower))
      .def_property_readonly("col_upper", vec_view(&LpData::col_upper))
      .def_property_readonly("row_lower", vec_view(&LpData::row_lower))
      .def_property_readonly("row_upper", vec_view(&LpData::row_upper))
      .def_property_readonly("row_group", vec_view(&LpData::row_group),
                             "Each row's family, an index into ROW_GROUPS.")
      .def_property_readonly("a_start", [](const py::object& self) {
        const Sparse& A = self.cast<const LpData&>().A;
        return readonly_view(A.outerIndexPtr(), A.outerSize() + 1, self);
      }, "A's column starts (compressed columns, int32).")
      .def_property_readonly("a_index", [](const py::object& self) {
        const Sparse& A = self.cast<const LpData&>().A;
        return readonly_view(A.innerIndexPtr(), A.nonZeros(), self);
      }, "A's row indices.")
      .def_property_readonly("a_value", [](const py::object& self) {
        const Sparse& A = self.cast<const LpData&>().A;
        return readonly_view(A.valuePtr(), A.nonZeros(), self);
      }, "A's values.")
      .def_property_readonly("A", [](const py::object& self) { return csc_view(self.cast<const LpData&>().A, self); },
                             "The constraint matrix (n_row x n_col) as scipy.sparse.csc_matrix over the LP's arrays.")
      .def_property_readonly("curvature", [](const py::object& self) {
        return csc_view(self.cast<const LpData&>().curvature, self);
      }, "Where each row depends nonlinearly on the discrete map (n_row x m G-values; see "
         "bench/second_order_probe.py): row multipliers y weight the map by curvature' y.")
      .def_property_readonly("final_state", [](const py::object& self) {
        return csc_view(self.cast<const LpData&>().final_state, self);
      }, "d X(m+1) / d x (2 n1 x n_col, scipy.sparse.csc_matrix): the identity on the last state columns "
         "in the sparse form, the transition recursion's last row in the condensed one.")
      .def("torques",
           [](const LpData& lp, const py::object& x_) {
             const CArray xa = as_carray(x_, "x");
             const auto x = columns(lp, xa);
             const int K = lp.torque_nodes, n = K > 0 ? (lp.col_zeta - lp.col_T) / K : 0;
             return to_series(Eigen::Map<const Mat>(x.data() + lp.col_T, n, K));
           },
           py::arg("x"), "The torque nodes of the columns x: (torque_nodes, n) [N m].")
      .def("payload",
           [](const LpData& lp, const py::object& x_) {
             const CArray xa = as_carray(x_, "x");
             const auto x = columns(lp, xa);
             return py::make_tuple(x[lp.col_mp], x[lp.col_Ip]);
           },
           py::arg("x"), "(m_p [kg], I_p [kg m^2]) of the columns x, as the LP holds them (not clipped at 0).")
      .def("predicted_final_state",
           [](const LpData& lp, const py::object& x_) {
             const CArray xa = as_carray(x_, "x");
             const auto x = columns(lp, xa);
             return Vec(lp.final_state_offset + lp.final_state * x);
           },
           py::arg("x"), "The LP's linear prediction of X(m+1) at the columns x (2 n1).")
      .def("with_bounds",
           [](const LpData& lp, const py::object& row_lower, const py::object& row_upper, const py::object& col_lower,
              const py::object& col_upper) {
             LpData out(lp);
             out.row_lower = replaced(row_lower, lp.row_lower, "row_lower");
             out.row_upper = replaced(row_upper, lp.row_upper, "row_upper");
             out.col_lower = replaced(col_lower, lp.col_lower, "col_lower");
             out.col_upper = replaced(col_upper, lp.col_upper, "col_upper");
             return out;
           },
           py::arg("row_lower") = py::none(), py::arg("row_upper") = py::none(), py::arg("col_lower") = py::none(),
           py::arg("col_upper") = py::none(), "A copy with the given bounds replaced (None: kept).")
      .def("__repr__", [](const LpData& lp) {
        return "LpData(" + std::to_string(lp.n_row) + " rows x " + std::to_string(lp.n_col) + " columns, " +
               std::to_string(lp.A.nonZeros()) + " non-zeros)";
      });

  mod.def("assemble_lp",
          [](const ArmModel& a, const Linearisation& lin, const LpSettings& s, const Transition* tr) {
            return without_gil([&] { return assemble_lp(a, lin, s, tr); });
          },
          py::arg("model"), py::arg("linearisation"), py::arg("settings"), py::arg("transition") = nullptr,
          "Assemble the LP of one ILP iteration about the linearisation (condensed form: pass its "
          "transition recursion).");
}

}  // namespace flexdlcc::bindings
