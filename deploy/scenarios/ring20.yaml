# 20 AUVs on a ring of helices, made by tests/bench/fleet_bench.py:ring_yaml(20).
name: ring20
duration_s: 400
seed: 7
rates: {control_hz: 10, plant_hz: 100}
coordination: {v_L: 0.5, a1: 1.0, a2: 3.0}
controller: {k_e: 800, delta1_m_s: -0.5, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}
vehicle_file: ../vehicles/sirene.yaml
graph:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10], [10, 11], [11, 12], [12, 13], [13, 14], [14, 15], [15, 16], [16, 17], [17, 18], [18, 19], [19, 20], [20, 1]]
link: {model: bernoulli, loss_prob: 0.3}
path_templates:
  helix: {type: helix, radius_m: 20, climb_m: 0.05, period: 400, phase_rad: "-3*pi/4"}
vehicles:
  - {id: 1, path: {template: helix, offset_m: [159.8, 0.0, 0]}, initial: {p_ned_m: [149.8, -15.0, -10], gamma: 2}}
  - {id: 2, path: {template: helix, offset_m: [152.0, 49.4, 0]}, initial: {p_ned_m: [142.0, 34.4, -5], gamma: -2}}
  - {id: 3, path: {template: helix, offset_m: [129.3, 93.9, 0]}, initial: {p_ned_m: [119.3, 78.9, 0], gamma: 5}}
  - {id: 4, path: {template: helix, offset_m: [93.9, 129.3, 0]}, initial: {p_ned_m: [83.9, 114.3, 5], gamma: 1}}
  - {id: 5, path: {template: helix, offset_m: [49.4, 152.0, 0]}, initial: {p_ned_m: [39.4, 137.0, 10], gamma: -3}}
  - {id: 6, path: {template: helix, offset_m: [0.0, 159.8, 0]}, initial: {p_ned_m: [-10.0, 144.8, -10], gamma: 4}}
  - {id: 7, path: {template: helix, offset_m: [-49.4, 152.0, 0]}, initial: {p_ned_m: [-59.4, 137.0, -5], gamma: 0}}
  - {id: 8, path: {template: helix, offset_m: [-93.9, 129.3, 0]}, initial: {p_ned_m: [-103.9, 114.3, 0], gamma: -4}}
  - {id: 9, path: {template: helix, offset_m: [-129.3, 93.9, 0]}, initial: {p_ned_m: [-139.3, 78.9, 5], gamma: 3}}
  - {id: 10, path: {template: helix, offset_m: [-152.0, 49.4, 0]}, initial: {p_ned_m: [-162.0, 34.4, 10], gamma: -1}}
  - {id: 11, path: {template: helix, offset_m: [-159.8, 0.0, 0]}, initial: {p_ned_m: [-169.8, -15.0, -10], gamma: -5}}
  - {id: 12, path: {template: helix, offset_m: [-152.0, -49.4, 0]}, initial: {p_ned_m: [-162.0, -64.4, -5], gamma: 2}}
  - {id: 13, path: {template: helix, offset_m: [-129.3, -93.9, 0]}, initial: {p_ned_m: [-139.3, -108.9, 0], gamma: -2}}
  - {id: 14, path: {template: helix, offset_m: [-93.9, -129.3, 0]}, initial: {p_ned_m: [-103.9, -144.3, 5], gamma: 5}}
  - {id: 15, path: {template: helix, offset_m: [-49.4, -152.0, 0]}, initial: {p_ned_m: [-59.4, -167.0, 10], gamma: 1}}
  - {id: 16, path: {template: helix, offset_m: [-0.0, -159.8, 0]}, initial: {p_ned_m: [-10.0, -174.8, -10], gamma: -3}}
  - {id: 17, path: {template: helix, offset_m: [49.4, -152.0, 0]}, initial: {p_ned_m: [39.4, -167.0, -5], gamma: 4}}
  - {id: 18, path: {template: helix, offset_m: [93.9, -129.3, 0]}, initial: {p_ned_m: [83.9, -144.3, 0], gamma: 0}}
  - {id: 19, path: {template: helix, offset_m: [129.3, -93.9, 0]}, initial: {p_ned_m: [119.3, -108.9, 5], gamma: -4}}
  - {id: 20, path: {template: helix, offset_m: [152.0, -49.4, 0]}, initial: {p_ned_m: [142.0, -64.4, 10], gamma: 3}}
