# The paper's first leg and a half turn, as segments; the paper's ship (vessel left out).
label: paper-half-circle
path:
  start: {x_m: 0, y_m: 0, psi_rad: 0}
  segments:
    - line: {length_m: 400, speed_mps: 4}
    - arc: {radius_m: 200, turn_angle_rad: 3.14159265, speed_mps: 3.867}
start: {x_m: 0, y_m: 10, psi_deg: 0}
controller:
  sample_time_s: 0.5
  observer: OBSERVER_KIND_EKF
disturbance: paper
check: {final_position_m: 5.0}
