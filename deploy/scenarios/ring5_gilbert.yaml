name: ring5
duration_s: 400
seed: 3
rates: {control_hz: 10, plant_hz: 100}
coordination: {v_L: 0.5, a1: 1.0, a2: 1.6}
controller: {k_e: 800, delta1_m_s: -0.5, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}
vehicle_file: ../vehicles/sirene.yaml
graph:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]
link:
  model: gilbert_elliott
  p_good_to_bad: 0.05
  p_bad_to_good: 0.2
  loss_good: 0.1
  loss_bad: 0.9
  delay: {bit_rate_bps: 256, propagation: true}
path_templates:
  helix: {type: helix, radius_m: 20, climb_m: 0.05, period: 400, phase_rad: "-3*pi/4"}
vehicles:
  - {id: 1, path: {template: helix, offset_m: [0, 0, -10]}, initial: {p_ned_m: [5, -10, -5]}}
  - {id: 2, path: {template: helix, offset_m: [0, 0, -5]}, initial: {p_ned_m: [5, -15, 0]}}
  - {id: 3, path: {template: helix, offset_m: [0, 0, 0]}, initial: {p_ned_m: [5, -20, 5]}}
  - {id: 4, path: {template: helix, offset_m: [0, 0, 5]}, initial: {p_ned_m: [0, -20, 10]}}
  - {id: 5, path: {template: helix, offset_m: [0, 0, 10]}, initial: {p_ned_m: [-5, -20, 15]}}
