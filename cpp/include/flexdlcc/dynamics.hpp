// Equations of motion of the flexible arm (docs/method.md §1): M(z) z'' = B tau - b(z, z'),
// b = c(z, z') + K z + dV_g/dz + D z'. Exact Jacobians by forward-mode AutoDiff of the
// inverse dynamics ID(z, z', z'') = M z'' + b, so that
//   df/dX = -M^-1 dID/dX (at z'' = f),  df/dtau = M^-1 B,  df/dm_p = -M^-1 dID/dm_p.
#pragma once

#include <Eigen/Cholesky>

#include "flexdlcc/model.hpp"

namespace flexdlcc {

using RefVec = Eigen::Ref<Vec>;
using CRefVec = Eigen::Ref<const Vec>;
using RefMat = Eigen::Ref<Mat>;

// Payload carried at the tip (docs/method.md §1.3): mass m_p [kg], inertia I_p [kg m^2].
struct Payload {
  double mass = 0.0;
  double inertia = 0.0;
};

// Buffers reused across calls (one per thread).
struct DynamicsData {
  explicit DynamicsData(const ArmModel& model);
  Mat M;                 // mass matrix
  Eigen::LLT<Mat> llt;   // its Cholesky factor
  Vec b;                 // bias forces b(z, z')
  Vec zdd;               // accelerations
  Mat dID;               // n1 x (2 n1 + 2): d ID / d[z, z', m_p, I_p]
};

// Mass matrix M(z) (n1 x n1, symmetric positive definite).
void mass_matrix(const ArmModel& model, const CRefVec& z, const Payload& pl, RefMat M);

// Inverse dynamics ID(z, z', z'') = M z'' + c + K z + dV_g/dz + D z' (n1), generalised forces.
void inverse_dynamics(const ArmModel& model, const CRefVec& z, const CRefVec& zd,
                      const CRefVec& zdd, const Payload& pl, RefVec Q);

// Static stiffness d(K z + dV_g/dz)/dz at z (n1 x n1), exact.
void static_stiffness(const ArmModel& model, const CRefVec& z, const Payload& pl, RefMat Kz);

// Factorises M(z) into data.llt; throws std::runtime_error when M is not positive definite.
void factorise_mass_matrix(const ArmModel& model, DynamicsData& data, const CRefVec& z,
                           const Payload& pl);

// X' = f(X, tau, m_p, I_p) (2 n1).
void state_derivative(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                      const CRefVec& tau, const Payload& pl, RefVec Xdot);

// f and its exact Jacobians: fX (2n1 x 2n1), fT (2n1 x n), fm, fI (2n1).
void state_derivative_jacobians(const ArmModel& model, DynamicsData& data, const CRefVec& X,
                                const CRefVec& tau, const Payload& pl, RefVec Xdot, RefMat fX,
                                RefMat fT, RefVec fm, RefVec fI);

// Kinetic and potential energy [J].
double kinetic_energy(const ArmModel& model, const CRefVec& X, const Payload& pl);
double potential_energy(const ArmModel& model, const CRefVec& z, const Payload& pl);

// Joint positions p_1..p_{n+1} (2 x (n+1)); the last column is the tip [m].
Mat joint_positions(const ArmModel& model, const CRefVec& z);
Vec2 tip_position(const ArmModel& model, const CRefVec& z);
// Tip Jacobian dp_tip/dz (2 x n1).
Mat tip_jacobian(const ArmModel& model, const CRefVec& z);
// Absolute end-effector orientation A_tip = A_n + s_n [rad].
double tip_angle(const ArmModel& model, const CRefVec& z);

// Tip deviation from the rigid pose d(z) = p_tip(z) - p_tip(theta, delta = 0) and its
// Jacobian dd/dz (2 x n1), docs/method.md §1.2 and §4.3.
Vec2 tip_deviation(const ArmModel& model, const CRefVec& z, Eigen::Ref<Eigen::Matrix<double, 2, Eigen::Dynamic>> J);

// Points along every link (for plots): (2 x n (samples)) at abscissae 0..L_i.
Mat link_shape(const ArmModel& model, const CRefVec& z, int samples_per_link);

}  // namespace flexdlcc
