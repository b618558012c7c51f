// Second-order information for a step with curvature (an SQP step): the Hessian of
// the constraint part of the Lagrangian, sum_j W_j . G_j(X(j), p_j), where G_j stacks the
// interval map F_j (2n1 values) and the [z, thetadot] values at its interior sub-steps
// (w (n_sub - 1) values, w = n1 + n), and W_j are the multiplier-weighted directions that
// the assembled rows put on them (LpData::curvature). One (2n1 + np) x (2n1 + np) block per
// interval over [X(j), T-part, m_p, I_p]: the intervals are independent given their node
// state and parameters, so the Hessian is block diagonal apart from the shared payload.
#pragma once

#include "flexdlcc/discretisation.hpp"

namespace flexdlcc {

// Central differences of the exact Jacobians along each variable of an interval:
// H(:, k) = (g(w + s_k e_k) - g(w - s_k e_k)) / (2 s_k), g(w) = [Px Pp; Sx Sp]^T W_j, then
// symmetrised. Its error is O(s^2) (s ~ 1e-5 of each variable's scale: ~1e-10 relative),
// against O(s) for one-sided differences at half the cost.
//   W: (2n1 + w (n_sub - 1)) x m, column j the weights of interval j (F part first, then the
//      sub-step values sub-step by sub-step as in IntervalJacobian::sub_x);
//   step: 2n1 + np difference steps s_k (> 0);
// returns (2n1 + np) x ((2n1 + np) m), block j in columns [(2n1 + np) j, ...).
Mat lagrangian_hessian(const ArmModel& model, const DiscreteMap& map, const Eigen::Ref<const Mat>& Xs,
                       const Eigen::Ref<const Mat>& T, const Payload& pl, const Eigen::Ref<const Mat>& W,
                       const CRefVec& step, int threads = 0);

}  // namespace flexdlcc
