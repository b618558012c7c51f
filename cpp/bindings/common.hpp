// Internal to the pybind11 layer: the numpy <-> Eigen conversions every expose_*.cpp uses, and
// the expose_* functions module.cpp calls. Bindings only convert and call the core; no logic.
// Time series cross as C-contiguous (K, width) numpy arrays, which are exactly the memory
// of column-major (width, K) Eigen matrices: mapped, not copied.
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>

#include "flexdlcc/discretisation.hpp"
#include "flexdlcc/dynamics.hpp"
#include "flexdlcc/model.hpp"

namespace flexdlcc::bindings {

namespace py = pybind11;

void expose_model(py::module_& mod, py::class_<ArmModel>& arm);
void expose_dynamics(py::module_& mod, py::module_& bench);
void expose_discretisation(py::module_& mod, py::module_& bench);
void expose_simulation(py::module_& mod);
void expose_lp(py::module_& mod);

using CArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using ConstMap = Eigen::Map<const Mat>;
using MutMap = Eigen::Map<Mat>;

// (K, width) C-contiguous array -> (width, K) column-major view.
inline ConstMap series_view(const CArray& a, Eigen::Index width, const char* name) {
  if (a.ndim() != 2 || a.shape(1) != width)
    throw std::invalid_argument(std::string(name) + " must have shape (K, " + std::to_string(width) +
                                "), got ndim " + std::to_string(a.ndim()) +
                                (a.ndim() == 2 ? " shape (" + std::to_string(a.shape(0)) + ", " + std::to_string(a.shape(1)) + ")" : std::string()));
  return ConstMap(a.data(), width, a.shape(0));
}

// Numeric input arrays: numpy's forcecast (and the Eigen caster) would silently convert
// complex (dropping the imaginary part), bool, string and object arrays to double. Only real
// dtypes (float, signed/unsigned integer) are accepted; anything else is a TypeError that
// names the argument. Strided, transposed and Fortran-order arrays are copied to C order.
inline py::array real_dtype(const py::handle& h, const char* name) {
  static const py::object asarray = py::module_::import("numpy").attr("asarray");
  py::array a = asarray(h);
  const char k = a.dtype().kind();
  if (k != 'f' && k != 'i' && k != 'u')
    throw py::type_error(std::string(name) + " must be an array of real numbers (float or integer), got dtype " +
                         py::str(a.dtype()).cast<std::string>());
  return a;
}

inline CArray as_carray(const py::handle& h, const char* name) {
  CArray a = CArray::ensure(real_dtype(h, name));
  if (!a) throw py::type_error(std::string(name) + ": cannot convert to a float64 array");
  return a;
}

inline Vec as_vec(const py::handle& h, const char* name) {
  CArray a = as_carray(h, name);
  if (a.ndim() != 1)
    throw std::invalid_argument(std::string(name) + " must be a 1-D array, got ndim " + std::to_string(a.ndim()));
  return Eigen::Map<const Vec>(a.data(), a.shape(0));
}

inline Mat as_mat(const py::handle& h, const char* name) {
  CArray a = as_carray(h, name);
  if (a.ndim() != 2)
    throw std::invalid_argument(std::string(name) + " must be a 2-D array, got ndim " + std::to_string(a.ndim()));
  Mat out(a.shape(0), a.shape(1));
  auto r = a.unchecked<2>();
  for (Eigen::Index i = 0; i < out.rows(); ++i)
    for (Eigen::Index j = 0; j < out.cols(); ++j) out(i, j) = r(i, j);
  return out;
}

inline void require_finite_output(const Eigen::Ref<const Mat>& r, const char* what) {
  if (!r.allFinite())
    throw std::invalid_argument(std::string(what) + ": non-finite result (inputs too large in magnitude)");
}

inline CArray new_series(Eigen::Index K, Eigen::Index width) { return CArray({K, width}); }

inline MutMap series_out(CArray& a) { return MutMap(a.mutable_data(), a.shape(1), a.shape(0)); }

// A (width, K) column-major matrix as a new (K, width) C-contiguous array.
inline CArray to_series(const Mat& M) {
  CArray out = new_series(M.cols(), M.rows());
  series_out(out) = M;
  return out;
}

// (m, rows, cols) C-order stack of matrices from column blocks of a column-major matrix.
inline CArray stack_blocks(const Mat& blocks, int rows, int cols, int m) {
  CArray out({m, rows, cols});
  auto r = out.mutable_unchecked<3>();
  for (int j = 0; j < m; ++j)
    for (int a = 0; a < rows; ++a)
      for (int b = 0; b < cols; ++b) r(j, a, b) = blocks(a, cols * j + b);
  return out;
}

inline Payload payload(double m, double I) { return Payload{m, I}; }

// f() with the GIL released: the long C++ calls (their inputs converted before, their results
// converted after, under the GIL).
template <class F>
auto without_gil(F&& f) {
  py::gil_scoped_release release;
  return f();
}

// A DynamicsData passed from Python must be the workspace of a model of the same size.
inline void check_data(const ArmModel& a, const DynamicsData& d) {
  if (d.M.rows() != a.n_coordinates())
    throw std::invalid_argument("data was created for a model with " + std::to_string(d.M.rows()) +
                                " coordinates, this model has " + std::to_string(a.n_coordinates()));
}

// An iterate from Python: states (m+1, 2n1) and torques (K, n), held as C-contiguous arrays
// and viewed as Eigen matrices (2n1 x (m+1), n x K).
struct Trajectory {
  CArray X, T;
  ConstMap Xv, Tv;
  Trajectory(const ArmModel& a, const py::object& X_, const py::object& T_)
      : X(as_carray(X_, "Xs")), T(as_carray(T_, "T")), Xv(series_view(X, a.n_state(), "states")),
        Tv(series_view(T, a.n_links(), "T")) {}
};

// Torques T (m or m+1, n) of a rollout under a discrete map: the array, its view and the
// number of intervals m (held torque: one row an interval; linear: one a node).
struct TorqueSeries {
  CArray T;
  ConstMap Tv;
  int m;
  TorqueSeries(const ArmModel& a, const py::object& T_, const DiscreteMap& dm)
      : T(as_carray(T_, "T")), Tv(series_view(T, a.n_links(), "T")),
        m(static_cast<int>(Tv.cols()) - (dm.linear_torque() ? 1 : 0)) {}
};

// A read-only numpy view of n values owned by the Python object `owner`, which the view keeps
// alive: results cross without copies and cannot be changed behind the core's back.
template <class T>
py::array_t<T> readonly_view(const T* data, py::ssize_t n, py::handle owner) {
  py::array_t<T> a({n}, {static_cast<py::ssize_t>(sizeof(T))}, data, owner);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

// A vector setting, converted and checked by as_vec on assignment.
template <class C>
void vec_field(py::class_<C>& cls, const char* name, Vec C::*member) {
  cls.def_property(
      name, [member](const C& s) { return s.*member; },
      [member, name](C& s, const py::object& v) { s.*member = as_vec(v, name); });
}

// Plain members of a struct as dict entries: put_fields(d, s, field("a", &S::a), ...) sets
// d["a"] = s.a, ... in that order.
template <class S, class M>
struct Field {
  const char* name;
  M S::*member;
};

template <class S, class M>
Field<S, M> field(const char* name, M S::*member) { return {name, member}; }

template <class S, class... M>
void put_fields(py::dict& d, const S& s, Field<S, M>... f) {
  ((d[f.name] = s.*f.member), ...);
}

// ---- convert, call, return -------------------------------------------------------------
// convert_call(f, "z", "zd") binds a function f(A...) whose `const Vec&` parameters arrive
// from Python as any array-like: the bound callable takes a py::object in their place,
// converts each with as_vec (the i-th vector parameter named by the i-th name in errors), left
// to right, and passes every other argument through unchanged.

namespace detail {

template <class A>
inline constexpr bool is_vec = std::is_same_v<std::decay_t<A>, Vec>;

template <class A>
using py_param = std::conditional_t<is_vec<A>, const py::object&, A>;

template <class A>
using converted = std::conditional_t<is_vec<A>, Vec, A>;

// How many of the first i parameters are vectors: the name index of parameter i.
template <class... A>
constexpr std::size_t vec_index(std::size_t i) {
  constexpr bool v[] = {is_vec<A>..., false};
  std::size_t c = 0;
  for (std::size_t k = 0; k < i; ++k) c += v[k] ? 1 : 0;
  return c;
}

template <class A, class P>
converted<A> convert(P&& p, const char* const* names, std::size_t i) {
  if constexpr (is_vec<A>)
    return as_vec(p, names[i]);
  else
    return std::forward<P>(p);
}

template <class R, class... A, std::size_t... I>
auto convert_call(R (*f)(A...), std::array<const char*, sizeof...(A) + 1> names, std::index_sequence<I...>) {
  return [f, names](py_param<A>... args) -> R {
    // Braced initialisation: the conversions run (and raise) in argument order.
    std::tuple<converted<A>...> c{convert<A>(std::forward<py_param<A>>(args), names.data(), vec_index<A...>(I))...};
    return std::apply(f, std::move(c));
  };
}

}  // namespace detail

template <class R, class... A, class... Names>
auto convert_call(R (*f)(A...), Names... names) {
  static_assert(sizeof...(Names) == (0 + ... + (detail::is_vec<A> ? 1 : 0)), "one name per vector parameter");
  std::array<const char*, sizeof...(A) + 1> n{names...};
  return detail::convert_call(f, n, std::index_sequence_for<A...>{});
}

}  // namespace flexdlcc::bindings
