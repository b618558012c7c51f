#include "flexdlcc/hessian.hpp"

#include <stdexcept>
#include <string>

#include "flexdlcc/parallel.hpp"

namespace flexdlcc {

Mat lagrangian_hessian(const ArmModel& model, const DiscreteMap& map, const Eigen::Ref<const Mat>& Xs,
                       const Eigen::Ref<const Mat>& T, const Payload& pl, const Eigen::Ref<const Mat>& W,
                       const CRefVec& step, int threads) {
  map.validate();
  const int n = model.n_links(), n1 = model.n_coordinates(), ns = 2 * n1;
  const bool linear = map.linear_torque();
  const int nT = map.torque_params(n), np = nT + 2, size = ns + np;
  const int m = static_cast<int>(Xs.cols()) - 1;
  const int S = map.n_sub - 1, w = n1 + n;
  if (Xs.rows() != ns || m < 1) throw std::invalid_argument("states must be 2n1 x (m+1) with m >= 1");
  if (T.rows() != n || T.cols() != (linear ? m + 1 : m))
    throw std::invalid_argument("torques must be n x " + std::to_string(linear ? m + 1 : m));
  if (W.rows() != ns + w * S || W.cols() != m)
    throw std::invalid_argument("weights must be (2n1 + (n1 + n)(n_sub - 1)) x m");
  if (step.size() != size || !(step.array() > 0).all())
    throw std::invalid_argument("difference steps must be 2n1 + np values > 0");
  if (!Xs.allFinite() || !T.allFinite() || !W.allFinite())
    throw std::invalid_argument("states, torques and weights must be finite");
  Mat H(size, size * m);

  // g(w) = J(w)^T W_j for the interval map and its sub-step values at w = [X, p].
  auto contracted = [&](DynamicsData& data, IntervalJacobian& J, const Vec& v, const Eigen::Ref<const Vec>& Wj,
                        Eigen::Ref<Vec> g) {
    Vec next(ns);
    Payload p = pl;
    p.mass = v[ns + nT];
    p.inertia = v[ns + nT + 1];
    const Vec Ta = v.segment(ns, n), Tb = linear ? Vec(v.segment(ns + n, n)) : Ta;
    interval_map(model, data, map, v.head(ns), Ta, Tb, p, next, &J);
    g.head(ns).noalias() = J.Px.transpose() * Wj.head(ns);
    g.tail(np).noalias() = J.Pp.transpose() * Wj.head(ns);
    if (S > 0) {
      g.head(ns).noalias() += J.sub_Jx.transpose() * Wj.tail(w * S);
      g.tail(np).noalias() += J.sub_Jp.transpose() * Wj.tail(w * S);
    }
  };

  parallel_ranges(m, threads, 2, [&](int begin, int end) {
    DynamicsData data(model);
    IntervalJacobian J;
    Vec v(size), gp(size), gm(size), g0(size);
    for (int j = begin; j < end; ++j) {
      v.head(ns) = Xs.col(j);
      v.segment(ns, n) = T.col(j);
      if (linear) v.segment(ns + n, n) = T.col(j + 1);
      v[ns + nT] = pl.mass;
      v[ns + nT + 1] = pl.inertia;
      auto Hj = H.block(0, size * j, size, size);
      bool have_g0 = false;
      for (int k = 0; k < size; ++k) {
        const double vk = v[k];
        if (k >= ns + nT && vk - step[k] < 0) {
          // m_p, I_p near 0 (no negative payload): the one-sided second-order formula
          // (-3 g(v) + 4 g(v + s) - g(v + 2 s)) / (2 s), also O(s^2).
          if (!have_g0) {
            contracted(data, J, v, W.col(j), g0);
            have_g0 = true;
          }
          v[k] = vk + step[k];
          contracted(data, J, v, W.col(j), gp);
          v[k] = vk + 2 * step[k];
          contracted(data, J, v, W.col(j), gm);
          v[k] = vk;
          Hj.col(k) = (-3 * g0 + 4 * gp - gm) / (2 * step[k]);
          continue;
        }
        v[k] = vk + step[k];
        contracted(data, J, v, W.col(j), gp);
        v[k] = vk - step[k];
        contracted(data, J, v, W.col(j), gm);
        v[k] = vk;
        Hj.col(k) = (gp - gm) / (2 * step[k]);
      }
      const Mat sym = 0.5 * (Hj + Hj.transpose());
      Hj = sym;
    }
  });
  return H;
}

}  // namespace flexdlcc
