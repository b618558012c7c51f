// Continuous simulation of the nonlinear model (the verification of docs/method.md §5.7): adaptive
// Gragg-Bulirsch-Stoer extrapolation (order 2K, default K = 7 -> order 14), restarted at
// every torque node so that torque corners never sit inside a step.
#pragma once

#include <functional>
#include <stdexcept>

#include "flexdlcc/dynamics.hpp"

namespace flexdlcc {

struct SimulationOptions {
  double rtol = 1e-10;
  double atol = 1e-12;
  int extrapolation_stages = 7;  // K: order 2K
  long max_steps = 10000000;
  int samples_per_interval = 1;  // output points per torque interval (>= 1)
  // Motors that saturate (empty: off): the torque applied is the commanded one clipped to
  // each motor's torque-speed line, -K1 - K2 qdot <= tau <= K1 - K2 qdot (n values each),
  // what a real DC motor delivers when the command asks for more.
  Vec stall_torque, speed_slope;  // K1 [N m], K2 [N m s/rad]
  bool saturates() const { return stall_torque.size() > 0; }
  // Polled every kPollSteps steps; returning true stops the run with SimulationInterrupted
  // (the bindings poll Python's signal handlers here, so Ctrl-C reaches a long simulation).
  std::function<bool()> interrupted;
  static constexpr long kPollSteps = 256;
};

struct SimulationInterrupted : std::runtime_error {
  SimulationInterrupted() : std::runtime_error("simulate: interrupted") {}
};

struct SimulationResult {
  Vec t;         // output times [s]
  Mat X;         // 2n1 x len(t) states
  long steps = 0, rejected = 0, evaluations = 0;
};

// Torque history: nodes t_nodes (K+1 increasing times), torques n x K (held on
// [t_j, t_{j+1})) or n x (K+1) (linear between nodes, when `linear`).
SimulationResult simulate(const ArmModel& model, const CRefVec& X0, const CRefVec& t_nodes,
                          const Eigen::Ref<const Mat>& torques, bool linear, const Payload& pl,
                          const SimulationOptions& opt);

}  // namespace flexdlcc
