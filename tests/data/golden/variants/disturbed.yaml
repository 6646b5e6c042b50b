extends: ../../../../deploy/scenarios/paper.yaml
name: disturbed
duration_s: 180
disturbances:
  - {type: current, v_ned_m_s: [0.1, 0.05, 0.0], start_s: 60, end_s: 90}
  - {type: thrust_loss, vehicle: 2, fraction: 0.5, start_s: 80, end_s: 110}
  - {type: push, vehicle: 1, t_s: 120.05, impulse_ned_n_s: [0.0, 2000.0, 0.0]}
