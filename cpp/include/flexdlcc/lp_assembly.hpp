// The LP of one ILP iteration (paper eqs. 14-34, docs/method.md §4), assembled as a column-wise sparse
// matrix ready for HiGHS, in either form:
//  - condensed: only m_p, I_p, torques and slacks are variables; every state is expanded by
//    the transition recursion X(j) = X0(j) + gamma m_p + sum alpha T (dense rows, O(m^2));
//  - sparse simultaneous: the states X(2..m+1) are variables too and the linearised dynamics
//    are equality rows (O(m) non-zeros).
// Both give the same LP optimum.
#pragma once

#include <Eigen/SparseCore>
#include <limits>
#include <vector>

#include "flexdlcc/transition.hpp"

namespace flexdlcc {

enum class LpForm { Condensed, Sparse };

// Constraint families, to say which one makes an LP infeasible.
enum class RowGroup : int {
  TorqueSpeed = 0,
  JointPosition,
  JointSpeed,
  Deflection,
  TipDeflection,
  FinalPosition,
  FinalVelocity,
  FinalDeflection,
  FinalDeflectionRate,
  Path,
  Dynamics,
  MoveLimit,
  Count
};
const char* row_group_name(RowGroup g);

constexpr double kInf = std::numeric_limits<double>::infinity();
// Elastic slack columns: one per path family TorqueSpeed .. TipDeflection, and Path.
constexpr int kElasticColumns = static_cast<int>(RowGroup::TipDeflection) + 2;

struct LpSettings {
  LpForm form = LpForm::Sparse;
  // Actuators (paper eq. 40): -K1 - K2 qdot <= T <= K1 - K2 qdot, per joint.
  bool torque_limits = true;
  Vec K1, K2;
  // Held torque T(j) acts on [t_j, t_j+1]: bound it with the joint speed at both ends, and
  // (torque_bound_substeps) at the interior sub-step points of the discrete map too.
  bool torque_bound_both_ends = true;
  bool torque_bound_substeps = true;
  bool tip_bound_substeps = true;  // the tip polygon at the interior sub-steps as well
  int substep_points = 4;          // at most this many interior points per interval (motor bounds)
  int tip_substep_points = 4;      // the same for the tip polygon (the tip deflection varies slowly)
  // Optional state bounds (+-inf: none).
  Vec q_lo, q_hi;    // n [rad]
  Vec qd_max;        // n [rad/s]
  Vec delta_max;     // n1 - n, per modal coordinate [m]
  // End-effector deflection: |d(j)| <= d_max as a regular polygon inscribed in the circle.
  double d_max = kInf;
  int polygon_sides = 8;
  // Final state: |X(m+1) - X_f| <= tol + scale_g zeta_g (g: joint position, joint velocity,
  // deflection, deflection rate).
  Vec X_final;       // 2 n1
  Vec final_tol;     // 2 n1 (+inf: that component is not imposed)
  // Weights w_q of the final rows, |w_q (X_q(m+1) - X_f,q)| <= tol_q + scale_g zeta_g, so that a
  // modal coordinate is bounded by the peak deflection its shape leaves along the link (empty: 1).
  Vec final_weight;  // 2 n1, > 0
  Eigen::Vector4d slack_scale = Eigen::Vector4d::Ones();
  double rho = 1e3;
  // Objective m_p + w_I I_p.
  bool optimise_inertia = false;
  double w_I = 0.0;
  double payload_max = kInf;  // eq. 20
  // Move limits around the iterate.
  Vec Delta_T;                 // n [N m]
  // Optional move limit on the step's jumps between consecutive torque nodes,
  // |(T - T^k)(j+1) - (T - T^k)(j)| <= Delta_jump: keeps each LP step smooth in time so that
  // it excites modes above the grid frequency less (empty or +inf: off).
  Vec Delta_jump;
  // Cost of moving the torques, per joint [objective units per N m]: the LP pays
  // step_cost[a] |T(a, i) - T^k(a, i)| at every torque node i (columns col_step). Among steps
  // of (nearly) equal merit it then takes the shortest instead of a vertex of the optimal face
  // at the move limit (empty or all 0: off).
  Vec step_cost;
  double Delta_m = kInf, Delta_I = kInf;
  // Given path (empty = free path): joint angles n x (m+1), tolerance eps_path [rad].
  Mat q_path;
  double eps_path = 1e-4;
  // Elastic mode (after an infeasible LP): every row of the families TorqueSpeed ..
  // TipDeflection and Path may be broken by scale_r e_g, one slack e_g >= 0 per family g at
  // cost rho, so the LP is always feasible and its objective is the ILP's l1 merit (row
  // scales as in the merit: K1, rad, rad/s, 1e-3 m, d_max, rad).
  bool elastic = false;
  // Cost of the elastic slacks (<= 0: rho). A penalty continuation lowers rho for the final
  // state only; the path constraints keep the full penalty, or a small one would let the LP
  // buy payload with motor-bound violations.
  double rho_elastic = 0.0;

  void validate(int n, int n1, int m) const;
};

struct LpData {
  int n_col = 0, n_row = 0;
  Vec cost, col_lower, col_upper, row_lower, row_upper;
  Eigen::SparseMatrix<double, Eigen::ColMajor, int> A;
  std::vector<int> row_group;
  // Column layout: [m_p, I_p, T(1..K) (n each, node-major), zeta (4), X(2..m+1) (sparse form)].
  int col_mp = 0, col_Ip = 1, col_T = 2, col_zeta = 0, col_X = -1;
  // Elastic slacks (elastic mode): one column per RowGroup from TorqueSpeed to Path, after
  // every other column (-1: none).
  int col_elastic = -1;
  // Torque-step magnitudes s >= |T - T^k| (node-major like T) when LpSettings::step_cost is
  // on, after the elastic slacks (-1: none).
  int col_step = -1;
  int torque_nodes = 0;
  // Where each row depends nonlinearly on the discrete map (for the SQP's Hessian of the
  // Lagrangian): row r is c_r(x) = sum_i curvature(r, i) G_i + (terms linear in the columns),
  // G the interval values of lagrangian_hessian, interval j in [(2n1 + w S) j, ...): the map
  // F_j first, then [z, thetadot] at each interior sub-step. The row multipliers y then weight
  // the map by W = curvature^T y. Rows linear in the columns (grid-point motor bounds, final
  // state, ...) have no entries; the tip-polygon rows carry the sub-step values only (the
  // curvature of the deviation d(z) itself is left out).
  Eigen::SparseMatrix<double, Eigen::ColMajor, int> curvature;
  // The LP's prediction of the final state, X(m+1) = final_state_offset + final_state x
  // (2n1 x n_col; in the sparse form it picks the last state columns, in the condensed form
  // it is the transition recursion's last row).
  Eigen::SparseMatrix<double, Eigen::ColMajor, int> final_state;
  Vec final_state_offset;
};

// Assemble the LP about the iterate held in `lin` (states, torques, payload). For the
// condensed form pass the transition recursion of the same linearisation.
LpData assemble_lp(const ArmModel& model, const Linearisation& lin, const LpSettings& s,
                   const Transition* transition);

}  // namespace flexdlcc
