// Discrete maps X(j+1) = F_j(X(j), T, m_p, I_p) over one interval of length Omega with n_sub
// equal sub-steps, and their exact Jacobians (the Psi matrices of paper eq. 6). docs/method.md §2.
#pragma once

#include <string>

#include "flexdlcc/dynamics.hpp"

namespace flexdlcc {

// Gauss2 (2-stage Gauss-Legendre, order 4, A-stable, |R(iy)| = 1) and Radau3 (3-stage Radau
// IIA, order 5, L-stable: damps unresolved fast modes) are implicit collocation Runge-Kutta
// schemes: their step is not limited by the arm's top modal frequency.
enum class Scheme { Euler, Trapezoid, RK4, Gauss2, Radau3 };

Scheme scheme_from_string(const std::string& name);
std::string scheme_name(Scheme s);
// The trapezoid scheme always holds torque linear between nodes T(j), T(j+1); the others
// (rk4, the collocation schemes) take the torque held or linear, as DiscreteMap::torque says.
inline bool torque_is_linear(Scheme s) { return s == Scheme::Trapezoid; }

// Butcher tableau of a collocation scheme (gauss2, radau3): stages K_i = f(Y + h sum_j a_ij K_j,
// tau(t + c_i h)), Y+ = Y + h sum_i b_i K_i. invalid_argument for the other schemes.
struct ButcherTableau {
  Mat A;
  Vec b, c;
  int stages() const { return static_cast<int>(b.size()); }
};
bool is_collocation(Scheme s);
const ButcherTableau& butcher_tableau(Scheme s);

// The torque between two nodes: held at T(j) over [t_j, t_j+1], or linear from T(j) to
// T(j+1) (continuous at the nodes: a torque step excites every mode, a ramp far less).
enum class TorqueShape { Held, Linear };

struct DiscreteMap {
  Scheme scheme = Scheme::RK4;
  int n_sub = 1;        // sub-steps per interval (>= 1)
  double Omega = 0.0;   // interval length [s]
  TorqueShape torque = TorqueShape::Held;  // (the trapezoid scheme is linear regardless)
  double newton_tol = 1e-12;  // implicit schemes (trapezoid, gauss2, radau3)
  int newton_max_iter = 50;
  // m + 1 torque nodes T(1..m+1), linear in between, instead of m held torques.
  bool linear_torque() const { return torque == TorqueShape::Linear || torque_is_linear(scheme); }
  // Torque parameters of one interval: n (held) or 2n (linear: T(j), T(j+1)).
  int torque_params(int n) const { return linear_torque() ? 2 * n : n; }
  void validate() const;
};

// Jacobians of one interval map: Px = dF/dX (2n1 x 2n1), Pp = dF/d[torques, m_p, I_p]
// (2n1 x (torque_params + 2)).
struct IntervalJacobian {
  // Only the sub-step values sub_x, no derivatives (Px, Pp, sub_Jx, sub_Jp are left alone).
  bool values_only = false;
  Mat Px;
  Mat Pp;
  // Coordinates and joint speeds [z, thetadot] (w = n1 + n values) at the interior sub-step
  // points s = 1..n_sub-1 (w x (n_sub-1)) and their Jacobians, stacked sub-step by sub-step
  // (w (n_sub-1) rows): motor bounds and tip deflection matter all along an interval.
  Mat sub_x, sub_Jx, sub_Jp;
};

// One interval: Ta = T(j), Tb = T(j+1) (ignored unless the torque is linear).
// Returns X(j+1); fills J when given (only its sub_x when J->values_only).
void interval_map(const ArmModel& model, DynamicsData& data, const DiscreteMap& map,
                  const CRefVec& X, const CRefVec& Ta, const CRefVec& Tb, const Payload& pl,
                  RefVec Xnext, IntervalJacobian* J);

// Nonlinear rollout from X1 under torques T (n x m held, or n x (m+1) linear):
// returns states 2n1 x (m+1).
Mat rollout(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1, const Eigen::Ref<const Mat>& T,
            const Payload& pl, int m);

// Discrete inverse dynamics along a joint path (given-path mode): the torques under which
// the map's joint angles hit q_path (n x (m+1)) at every grid point, found interval by
// interval by Newton's method on dF/dT (the joint angles are collocated with the torques, so
// the tracking is well posed; the deflections follow). T_guess (n x m held, n x (m+1)
// linear) starts each Newton solve; with linear torque T(0) is kept. An interval whose solve
// fails (singular, non-finite, no convergence in max_iter) ends the tracking: from there on
// the guess is kept and failed_interval says where (-1: none).
struct PathTracking {
  Mat T;                    // n x (m or m+1)
  Mat Xs;                   // 2n1 x (m+1), the rollout under T
  double max_residual = 0;  // max |q(j) - q_path(j)| over the tracked grid points [rad]
  int failed_interval = -1;
};
PathTracking track_joint_path(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1,
                              const Eigen::Ref<const Mat>& q_path, const Eigen::Ref<const Mat>& T_guess,
                              const Payload& pl, double tol = 1e-12, int max_iter = 30);

// Linearisation of all m intervals about an iterate (states Xs 2n1 x (m+1), torques T):
// Psi_x[j] (2n1 x 2n1), Psi_p[j] (2n1 x (torque_params + 2)), F[j] = F_j(X(j)) (2n1).
struct Linearisation {
  int m = 0, n = 0, n1 = 0;
  DiscreteMap map;
  Mat Psi_x;   // 2n1 x (2n1 m), block j in columns [2n1 j, 2n1 (j+1))
  Mat Psi_p;   // 2n1 x (np m), block j in columns [np j, np (j+1)), np = torque_params + 2
  // Interior sub-step [z, thetadot] (w (n_sub-1) x m, w = n1 + n) and their Jacobians, block j
  // in columns [2n1 j, ...) and [np j, ...) of sub_Jx (w (n_sub-1) x 2n1 m) and sub_Jp.
  Mat sub_x, sub_Jx, sub_Jp;
  int sub_width() const { return n1 + n; }
  Mat F;       // 2n1 x m, nonlinear map of each interval at the iterate
  Mat Xs;      // 2n1 x (m+1), the iterate
  Mat T;       // n x (m or m+1), the iterate's torques
  Payload payload;
  // false: made by rollout_values, every Jacobian above is zero.
  bool has_jacobians = true;
  int np() const { return map.torque_params(n) + 2; }
  Eigen::Block<const Mat> psi_x(int j) const { return Psi_x.block(0, 2 * n1 * j, 2 * n1, 2 * n1); }
  Eigen::Block<const Mat> psi_p(int j) const { return Psi_p.block(0, np() * j, 2 * n1, np()); }
  int interior_substeps() const { return map.n_sub - 1; }
};

// threads: worker threads for the independent intervals (0 = hardware concurrency).
Linearisation linearise(const ArmModel& model, const DiscreteMap& map, const Eigen::Ref<const Mat>& Xs,
                        const Eigen::Ref<const Mat>& T, const Payload& pl, int threads = 0);

// The rollout from X1 under T (as `rollout`) held as a Linearisation without derivatives:
// states, F_j and the interior sub-step values as linearise() would hold them about that
// rollout, every Jacobian zero (has_jacobians = false). Assembled into an LP, each row's value
// at the rollout (A x minus its constant, see the projection) is then the nonlinear
// constraint value there, at the cost of a rollout instead of a linearisation (the
// projection's passes need only those values).
Linearisation rollout_values(const ArmModel& model, const DiscreteMap& map, const CRefVec& X1,
                             const Eigen::Ref<const Mat>& T, const Payload& pl, int m);

// Multiple shooting: every interval mapped from its own node state Xs(j) (not from the end of
// the previous interval): F_j (2n1 x m) and [z, thetadot] at its interior sub-steps
// (w (n_sub-1) x m, w = n1 + n, sub-step by sub-step as Linearisation::sub_x), the values the
// SQP merit judges, without the Jacobians (a third of linearise's cost).
struct Shooting {
  Mat F, sub_x;
};
Shooting shoot(const ArmModel& model, const DiscreteMap& map, const Eigen::Ref<const Mat>& Xs,
               const Eigen::Ref<const Mat>& T, const Payload& pl, int threads = 0);

// Highest natural frequency, or growth rate sqrt(|lambda|) of an unstable mode, of the
// linearised model (free joints) at z [rad/s].
double max_natural_frequency(const ArmModel& model, const CRefVec& z, const Payload& pl);

}  // namespace flexdlcc
