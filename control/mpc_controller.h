// The model predictive controller: the paper's algorithm (Figure 3, steps
// 3-7) in one Step():
//
//   3. observe eta_k -> nu_hat_k (direct observer or EKF); linearise and
//      condense the prediction Y = H v + b (eq. 16-17; `paper` or `ltv`);
//   4. d_hat_k from eq. 15 (direct observer) or from the EKF's states;
//   5. solve the QP of eq. 18 (exact dual active-set, or the paper's GA);
//   6. u_k from the solution (eq. 19, with the sign of increments '+');
//   7. apply u_k - d_hat, within the actuator bounds.
//
// The QP's variables are the absolute inputs over the control horizon,
// scaled by kInputScale, so that the applied-input bounds over the whole
// horizon are simple bounds; the objective is eq. 18 unchanged,
//   J = sum_i (y_{k+i} - r_{k+i})' Q (y_{k+i} - r_{k+i}) + sum_i du_i' R du_i,
// with du_0 = u_k - u_{k-1}. Rate bounds |du_i| <= du_max are general rows.
//
// Compensation timing: the paper applies u_k - d_hat_{k-1} (step 7 uses the
// estimate of the previous cycle); `paper` mode does exactly that, `ltv` mode
// uses d_hat_k, one sample fresher. With compensation the prediction assumes
// the plant sees u (the disturbance cancelled); without, u + d_hat.
//
// Fallback: when the solver does not return an optimal (QP) or feasible (GA)
// point, the previous u is kept, clipped to the bounds, and the result says
// so (fallback = true, solver_status as returned).
//
// A rejected step changes nothing (controller.h): besides the checks of the
// input itself, a step whose sample the observer or the estimator cannot take
// (e.g. a finite pose whose difference quotient overflows, or an estimate
// that is not finite) is rejected with InvalidArgument after restoring their
// state from a snapshot taken at the start of the step (SaveState into a
// preallocated buffer). Observers without snapshot support cannot be rolled
// back and are left as the failed update left them.
//
// An OK step never returns a non-finite control: a solution or compensated
// input that is not finite is rejected the same way (defence in depth behind
// RestoreState, which validates what it reads and changes nothing on error).
//
// Outliers: every measured pose passes a PoseGate (pose_gate.h) before the
// observer; a rejected fix is a missing sample, and when the gate
// re-initialises the observer the disturbance estimators restart too
// (StepResult::pose_rejected / estimates_reset). Failures that no input can
// cure never reject a step forever: a disturbance estimate that would not be
// finite restarts the estimator (d_hat = 0 for that step), and a QP solution
// that is not finite counts as a solver failure (fallback). The disturbance
// estimate used is clamped to kDisturbanceEnvelope times the largest input
// bound per channel: beyond that no compensation can act on it, and a glitch
// cannot make it astronomically large.
//
// After the first Step, Step() performs no heap allocation (the QP and GA
// workspaces, prediction buffers, the rollback snapshot and the result's
// vectors are preallocated).
#ifndef SHIPCTL_CONTROL_MPC_CONTROLLER_H_
#define SHIPCTL_CONTROL_MPC_CONTROLLER_H_

#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "control/controller.h"
#include "control/delay_compensated_estimator.h"
#include "control/disturbance_estimator.h"
#include "control/ga_solver.h"
#include "control/observer.h"
#include "control/pose_gate.h"
#include "control/prediction.h"
#include "control/qp.h"
#include "control/qp_solver.h"
#include "control/reference.h"

namespace shipctl::control {

enum class SolverKind { kQp, kGa };

// |d_hat| is clamped to this multiple of the largest |bound| of its channel.
inline constexpr double kDisturbanceEnvelope = 10.0;

// Largest input weight R per the square of its channel's largest |bound|.
inline constexpr double kMaxInputWeightPerBound = 1e9;

// Weights and bounds that may change during a session (UpdateSession).
struct MpcTuning {
  Vector3d q{1.0, 1.0, 100.0};           // Q diagonal per stage: x, y (1/m^2), psi (1/rad^2)
  Vector2d r{0.001, 0.001};              // R diagonal per stage on du, per (1e5 N)^2, (1e5 N m)^2
  double terminal_weight = 1.0;          // multiplier on Q at stage N
  double reference_gain = 0.0;           // K' of section 3.5, in [0, 1)
  Vector2d rate_max = Vector2d::Zero();  // |du| bound per step (N, N m); 0 = none
  InputBounds bounds;                    // bounds on the applied input

  absl::Status Validate() const;
};

struct MpcConfig {
  PredictionConfig prediction;  // ship, Ta, N, Nc, linearisation mode
  MpcTuning tuning;
  SolverKind solver = SolverKind::kQp;
  QpSolverSettings qp;
  GaSolverSettings ga;
  bool compensate = true;  // step 7: apply u - d_hat
  // LTV only: the heading term of the objective weighs the course error
  // instead, course = heading + the drift angle beta = atan2(v, u) the hull
  // slides at, linearised along the plan (PredictionConfig::course_output),
  // against the path's tangent. An underactuated hull turns at a drift angle
  // (no sway input) and builds it with its sway time constant; a heading
  // held on the tangent pulls against the position terms there.
  bool drift_angle_reference = false;
  PoseGateConfig gate;     // outlier rejection and recovery in front of the observer

  absl::Status Validate() const;
};

class MpcController : public Controller {
 public:
  // `observer` is required. With observers that do not estimate the
  // disturbance themselves (the direct observer) one estimator is used:
  // `delayed` (timing-consistent, also corrects the velocity) if given, else
  // `estimator` (eq. 15 as written); both may be null otherwise.
  // `reference` may be null if every step carries a preview.
  static absl::StatusOr<std::unique_ptr<MpcController>> Create(
      const MpcConfig& config, std::unique_ptr<StateObserver> observer,
      std::unique_ptr<DisturbanceEstimator> estimator, std::shared_ptr<const Reference> reference,
      std::unique_ptr<DelayCompensatedEstimator> delayed = nullptr);

  absl::Status Step(const StepInput& in, StepResult* out) override;
  void SaveState(StateWriter& w) const override;
  absl::Status RestoreState(StateReader& r) override;
  ControllerState GetState() const override;
  absl::Status SetState(const ControllerState& state) override;

  // Replaces weights and bounds from the next step on (validated first).
  absl::Status SetTuning(const MpcTuning& tuning);
  void SetReference(std::shared_ptr<const Reference> reference) {
    reference_ = std::move(reference);
  }

  const MpcConfig& config() const { return config_; }
  // The QP of the last step (scaled inputs), e.g. for benchmarks.
  const QpProblem& last_qp() const { return qp_; }

 private:
  MpcController(const MpcConfig& config, std::unique_ptr<StateObserver> observer,
                std::unique_ptr<DisturbanceEstimator> estimator,
                std::shared_ptr<const Reference> reference,
                std::unique_ptr<DelayCompensatedEstimator> delayed);
  absl::Status ValidateInput(const StepInput& in) const;
  void BuildQp(const Vector2d& d_comp);
  // Snapshot of the observer's and estimators' states into rollback_, and
  // back (after a failed update).
  void SaveComponents();
  void RestoreComponents();

  MpcConfig config_;
  std::unique_ptr<StateObserver> observer_;
  std::unique_ptr<DisturbanceEstimator> estimator_;
  std::unique_ptr<DelayCompensatedEstimator> delayed_;
  std::shared_ptr<const Reference> reference_;
  Predictor predictor_;
  QpSolver qp_solver_;
  GaSolver ga_solver_;
  PoseGate gate_;

  // Per-step state.
  bool initialized_ = false;
  double t_prev_ = 0.0;
  Vector2d u_prev_ = Vector2d::Zero();        // u_{k-1}, the MPC output
  Vector2d applied_prev_ = Vector2d::Zero();  // the input applied over [t_{k-1}, t_k)
  Vector2d d_hat_prev_ = Vector2d::Zero();    // d_hat_{k-1}
  Vector3d nu_prev_ = Vector3d::Zero();
  Vector3d error_prev_ = Vector3d::Zero();  // e_k for reference shaping

  // Buffers (sized once).
  std::vector<Vector2d> u_plan_;     // N inputs of the last solution (SI)
  std::vector<Vector2d> u_nominal_;  // shifted plan for the next linearisation
  Eigen::VectorXd ref_;              // stacked reference r (3N)
  std::vector<Vector3d> ref_pose_;   // the reference poses of the horizon, unwrapped
  Eigen::VectorXd qdiag_;            // stacked Q (3N)
  Eigen::MatrixXd hs_;               // H scaled to kInputScale units
  Eigen::MatrixXd hq_;               // hs' * Q
  Eigen::VectorXd resid_;            // b - r
  Eigen::VectorXd y_pred_;
  QpProblem qp_;
  std::vector<double> rollback_;  // capacity reserved once
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_MPC_CONTROLLER_H_
