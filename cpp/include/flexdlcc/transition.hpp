// Condensed state-transition form of the linearised dynamics (paper eqs. 7-13, docs/method.md §3):
//   X(j+1) = X0(j+1) + gamma_j m_p + gamma^I_j I_p + sum_i alpha_{j,i} T(i),
//   X0(1) = X(1), X0(j+1) = Psi_x,j X0(j) + Psi_j,
//   gamma_j = Psi_x,j gamma_{j-1} + Psi_m,j, alpha_{j,j} = Psi_T,j, alpha_{j,i} = Psi_x,j alpha_{j-1,i}.
// With torque linear between nodes (trapezoid) interval j also feeds T(j+1):
//   alpha_{j,j+1} = Psi_Tb,j and alpha_{j,j} = Psi_x,j alpha_{j-1,j} + Psi_Ta,j.
// Memory and time O(m^2).
#pragma once

#include <vector>

#include "flexdlcc/discretisation.hpp"

namespace flexdlcc {

struct Transition {
  int m = 0, n = 0, n1 = 0;
  bool linear_torque = false;
  Mat X0;       // 2n1 x (m+1): X0(1) = X(1), ...
  Mat gamma_m;  // 2n1 x (m+1): column j+1 is gamma_j (column 0 = gamma_0 = 0)
  Mat gamma_I;  // 2n1 x (m+1)
  // alpha[j] (j = 0..m): 2n1 x (n * torque nodes feeding X(j+1)... ) -- the dependence of
  // state column j (X(j+1) in 1-based notation) on torque nodes 0..c_j-1, c_j = j (held) or
  // j+1 (linear, j >= 1). alpha[0] is empty: X(1) is given.
  std::vector<Mat> alpha;
  int torque_nodes() const { return linear_torque ? m + 1 : m; }
  // Number of torque nodes that state column j depends on.
  int nodes_feeding(int j) const { return j == 0 ? 0 : (linear_torque ? j + 1 : j); }
  std::size_t bytes() const;
};

// The affine term Psi_j = F_j(X^k(j)) - Psi_x X^k(j) - Psi_p p^k of each interval (2n1 x m).
Mat affine_terms(const Linearisation& lin);

Transition transition_recursion(const Linearisation& lin);

}  // namespace flexdlcc
