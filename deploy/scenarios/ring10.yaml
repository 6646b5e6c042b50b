# 10 AUVs on a ring of helices, made by tests/bench/fleet_bench.py:ring_yaml(10).
name: ring10
duration_s: 400
seed: 7
rates: {control_hz: 10, plant_hz: 100}
coordination: {v_L: 0.5, a1: 1.0, a2: 3.0}
controller: {k_e: 800, delta1_m_s: -0.5, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}
vehicle_file: ../vehicles/sirene.yaml
graph:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10], [10, 1]]
link: {model: bernoulli, loss_prob: 0.3}
path_templates:
  helix: {type: helix, radius_m: 20, climb_m: 0.05, period: 400, phase_rad: "-3*pi/4"}
vehicles:
  - {id: 1, path: {template: helix, offset_m: [80.9, 0.0, 0]}, initial: {p_ned_m: [70.9, -15.0, -10], gamma: 2}}
  - {id: 2, path: {template: helix, offset_m: [65.5, 47.6, 0]}, initial: {p_ned_m: [55.5, 32.6, -5], gamma: -2}}
  - {id: 3, path: {template: helix, offset_m: [25.0, 76.9, 0]}, initial: {p_ned_m: [15.0, 61.9, 0], gamma: 5}}
  - {id: 4, path: {template: helix, offset_m: [-25.0, 76.9, 0]}, initial: {p_ned_m: [-35.0, 61.9, 5], gamma: 1}}
  - {id: 5, path: {template: helix, offset_m: [-65.5, 47.6, 0]}, initial: {p_ned_m: [-75.5, 32.6, 10], gamma: -3}}
  - {id: 6, path: {template: helix, offset_m: [-80.9, 0.0, 0]}, initial: {p_ned_m: [-90.9, -15.0, -10], gamma: 4}}
  - {id: 7, path: {template: helix, offset_m: [-65.5, -47.6, 0]}, initial: {p_ned_m: [-75.5, -62.6, -5], gamma: 0}}
  - {id: 8, path: {template: helix, offset_m: [-25.0, -76.9, 0]}, initial: {p_ned_m: [-35.0, -91.9, 0], gamma: -4}}
  - {id: 9, path: {template: helix, offset_m: [25.0, -76.9, 0]}, initial: {p_ned_m: [15.0, -91.9, 5], gamma: 3}}
  - {id: 10, path: {template: helix, offset_m: [65.5, -47.6, 0]}, initial: {p_ned_m: [55.5, -62.6, 10], gamma: -1}}
