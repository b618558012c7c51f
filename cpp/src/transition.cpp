#include "flexdlcc/transition.hpp"

namespace flexdlcc {

namespace {
// Parameter vector p^k of interval j at the iterate: [T(j) (, T(j+1)), m_p, I_p].
Vec interval_params(const Linearisation& lin, int j) {
  const int n = lin.n, nT = lin.map.torque_params(n);
  Vec p(nT + 2);
  p.head(n) = lin.T.col(j);
  if (nT == 2 * n) p.segment(n, n) = lin.T.col(j + 1);
  p[nT] = lin.payload.mass;
  p[nT + 1] = lin.payload.inertia;
  return p;
}
}  // namespace

std::size_t Transition::bytes() const {
  std::size_t b = sizeof(double) * (X0.size() + gamma_m.size() + gamma_I.size());
  for (const Mat& a : alpha) b += sizeof(double) * a.size();
  return b;
}

Mat affine_terms(const Linearisation& lin) {
  const int ns = 2 * lin.n1;
  Mat psi(ns, lin.m);
  for (int j = 0; j < lin.m; ++j)
    psi.col(j) = lin.F.col(j) - lin.psi_x(j) * lin.Xs.col(j) - lin.psi_p(j) * interval_params(lin, j);
  return psi;
}

Transition transition_recursion(const Linearisation& lin) {
  const int m = lin.m, n = lin.n, ns = 2 * lin.n1;
  const bool linear = lin.map.linear_torque();
  const int nT = lin.map.torque_params(n);
  Transition tr;
  tr.m = m;
  tr.n = n;
  tr.n1 = lin.n1;
  tr.linear_torque = linear;
  tr.X0.resize(ns, m + 1);
  tr.gamma_m = Mat::Zero(ns, m + 1);
  tr.gamma_I = Mat::Zero(ns, m + 1);
  tr.alpha.resize(m + 1);
  tr.alpha[0].resize(ns, 0);
  tr.X0.col(0) = lin.Xs.col(0);
  const Mat psi = affine_terms(lin);
  for (int j = 0; j < m; ++j) {
    const auto Px = lin.psi_x(j);
    const auto Pp = lin.psi_p(j);
    tr.X0.col(j + 1) = Px * tr.X0.col(j) + psi.col(j);
    tr.gamma_m.col(j + 1) = Px * tr.gamma_m.col(j) + Pp.col(nT);
    tr.gamma_I.col(j + 1) = Px * tr.gamma_I.col(j) + Pp.col(nT + 1);
    const int prev = tr.nodes_feeding(j), cur = tr.nodes_feeding(j + 1);
    Mat& a = tr.alpha[j + 1];
    a = Mat::Zero(ns, n * cur);
    if (prev > 0) a.leftCols(n * prev).noalias() = Px * tr.alpha[j];
    a.middleCols(n * j, n) += Pp.leftCols(n);              // T(j)
    if (linear) a.middleCols(n * (j + 1), n) += Pp.middleCols(n, n);  // T(j+1)
  }
  return tr;
}

}  // namespace flexdlcc
