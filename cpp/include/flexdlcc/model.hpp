// Robot description (immutable once built): links, modes, modal integrals. docs/method.md §1.
#pragma once

#include <Eigen/Dense>
#include <stdexcept>
#include <string>
#include <vector>

namespace flexdlcc {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using Vec2 = Eigen::Vector2d;
using Mat2 = Eigen::Matrix2d;

// Largest number of clamped-free modes per link we accept: beyond this the modes
// are far above any frequency a discretised trajectory can resolve.
constexpr int kMaxModesPerLink = 20;

struct LinkParams {
  double length = 1.0;           // L_i [m]
  double mass_per_length = 1.0;  // mu_i [kg/m]
  double EI = 1.0;               // bending stiffness [N m^2]
  int modes = 1;                 // N_i >= 0
  double hub_mass = 0.0;         // m_h,i [kg] at joint i
  double hub_inertia = 0.0;      // J_h,i [kg m^2]
  double damping_ratio = 0.0;    // z_i, modal damping ratio
  // The body the mode shapes are computed with at the link's tip (clamped-mass modes):
  // 0 and 0 give the clamped-free modes of the bare link.
  double shape_tip_mass = 0.0;     // M_t [kg]
  double shape_tip_inertia = 0.0;  // J_t [kg m^2]
};

struct ArmParams {
  std::vector<LinkParams> links;
  double tip_mass = 0.0;     // m_e [kg]
  double tip_inertia = 0.0;  // I_e [kg m^2]
  Vec2 gravity = Vec2::Zero();  // g [m/s^2], in the plane of motion
};

// Clamped-free Euler-Bernoulli root beta_k L (k = 1, 2, ...).
double clamped_free_root(int k);

// Clamped-mass root beta_k L (k = 1, 2, ...) of a link clamped at x = 0 carrying a rigid
// body at x = L of mass ratio M_t / (mu L) and inertia ratio J_t / (mu L^3):
// EI phi''(L) = J_t w^2 phi'(L), EI phi'''(L) = -M_t w^2 phi(L). Both ratios 0: clamped-free.
double clamped_mass_root(int k, double mass_ratio, double inertia_ratio);

// Mode shape phi_k(x) = cosh bx - cos bx - s (sinh bx - sin bx), normalised to
// phi_k(L) = 1, and its first two derivatives.
struct ModeShape {
  ModeShape(double beta, double L, double mass_ratio = 0.0, double inertia_ratio = 0.0);
  double beta;   // beta_k / L [1/m]
  double L;
  // s in exponential form (model.cpp): a = (1 - s) e^{bL} / 2, c = (1 + s) / 2, norm = 1 / phi(L).
  double s, a_scaled, c, norm;
  double value(double x) const;
  double slope(double x) const;      // phi'
  double curvature(double x) const;  // phi''
};

// Per-link constants: every spatial integral the dynamics needs (Gauss-Legendre).
struct LinkModel {
  LinkParams p;
  int first_mode = 0;  // index of delta_i1 in z
  double mass = 0;     // int mu dx
  double Sx = 0;       // int mu x dx
  double Ixx = 0;      // int mu x^2 dx
  Vec S;               // int mu phi_k dx
  Vec Sxk;             // int mu x phi_k dx
  Mat Mphi;            // int mu phi_k phi_l dx
  Mat K;               // int EI phi_k'' phi_l'' dx
  Vec tip_slope;       // phi_k'(L)
  Vec omega;           // natural frequencies of the clamped link and its shape tip body, beta_k^2 sqrt(EI/(mu L^4)) [rad/s]
  Vec damping;         // 2 z w_k M_kk, diagonal modal damping coefficients
  std::vector<ModeShape> shapes;
};

class ArmModel {
 public:
  explicit ArmModel(const ArmParams& params);

  int n_links() const { return static_cast<int>(links_.size()); }
  int n_coordinates() const { return n1_; }  // n_1 = n + sum N_i
  int n_state() const { return 2 * n1_; }
  int n_modes() const { return n1_ - n_links(); }
  const std::vector<LinkModel>& links() const { return links_; }
  const LinkModel& link(int i) const { return links_[i]; }
  double tip_mass() const { return tip_mass_; }
  double tip_inertia() const { return tip_inertia_; }
  const Vec2& gravity() const { return gravity_; }
  bool has_gravity() const { return gravity_.squaredNorm() > 0; }

 private:
  std::vector<LinkModel> links_;
  int n1_ = 0;
  double tip_mass_ = 0, tip_inertia_ = 0;
  Vec2 gravity_ = Vec2::Zero();
};

// Shape checks shared by every entry point: throw std::invalid_argument naming the argument.
void require_size(const Eigen::Ref<const Vec>& v, Eigen::Index n, const char* name);
void require_finite(const Eigen::Ref<const Vec>& v, const char* name);
void require_finite_scalar(double v, const char* name);

}  // namespace flexdlcc
