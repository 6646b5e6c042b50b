# 50 AUVs on a ring of helices, made by tests/bench/fleet_bench.py:ring_yaml(50).
name: ring50
duration_s: 400
seed: 7
rates: {control_hz: 10, plant_hz: 100}
coordination: {v_L: 0.5, a1: 1.0, a2: 3.0}
controller: {k_e: 800, delta1_m_s: -0.5, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}
vehicle_file: ../vehicles/sirene.yaml
graph:
  edges: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10], [10, 11], [11, 12], [12, 13], [13, 14], [14, 15], [15, 16], [16, 17], [17, 18], [18, 19], [19, 20], [20, 21], [21, 22], [22, 23], [23, 24], [24, 25], [25, 26], [26, 27], [27, 28], [28, 29], [29, 30], [30, 31], [31, 32], [32, 33], [33, 34], [34, 35], [35, 36], [36, 37], [37, 38], [38, 39], [39, 40], [40, 41], [41, 42], [42, 43], [43, 44], [44, 45], [45, 46], [46, 47], [47, 48], [48, 49], [49, 50], [50, 1]]
link: {model: bernoulli, loss_prob: 0.3}
path_templates:
  helix: {type: helix, radius_m: 20, climb_m: 0.05, period: 400, phase_rad: "-3*pi/4"}
vehicles:
  - {id: 1, path: {template: helix, offset_m: [398.1, 0.0, 0]}, initial: {p_ned_m: [388.1, -15.0, -10], gamma: 2}}
  - {id: 2, path: {template: helix, offset_m: [395.0, 49.9, 0]}, initial: {p_ned_m: [385.0, 34.9, -5], gamma: -2}}
  - {id: 3, path: {template: helix, offset_m: [385.6, 99.0, 0]}, initial: {p_ned_m: [375.6, 84.0, 0], gamma: 5}}
  - {id: 4, path: {template: helix, offset_m: [370.2, 146.6, 0]}, initial: {p_ned_m: [360.2, 131.6, 5], gamma: 1}}
  - {id: 5, path: {template: helix, offset_m: [348.9, 191.8, 0]}, initial: {p_ned_m: [338.9, 176.8, 10], gamma: -3}}
  - {id: 6, path: {template: helix, offset_m: [322.1, 234.0, 0]}, initial: {p_ned_m: [312.1, 219.0, -10], gamma: 4}}
  - {id: 7, path: {template: helix, offset_m: [290.2, 272.6, 0]}, initial: {p_ned_m: [280.2, 257.6, -5], gamma: 0}}
  - {id: 8, path: {template: helix, offset_m: [253.8, 306.8, 0]}, initial: {p_ned_m: [243.8, 291.8, 0], gamma: -4}}
  - {id: 9, path: {template: helix, offset_m: [213.3, 336.2, 0]}, initial: {p_ned_m: [203.3, 321.2, 5], gamma: 3}}
  - {id: 10, path: {template: helix, offset_m: [169.5, 360.3, 0]}, initial: {p_ned_m: [159.5, 345.3, 10], gamma: -1}}
  - {id: 11, path: {template: helix, offset_m: [123.0, 378.7, 0]}, initial: {p_ned_m: [113.0, 363.7, -10], gamma: -5}}
  - {id: 12, path: {template: helix, offset_m: [74.6, 391.1, 0]}, initial: {p_ned_m: [64.6, 376.1, -5], gamma: 2}}
  - {id: 13, path: {template: helix, offset_m: [25.0, 397.4, 0]}, initial: {p_ned_m: [15.0, 382.4, 0], gamma: -2}}
  - {id: 14, path: {template: helix, offset_m: [-25.0, 397.4, 0]}, initial: {p_ned_m: [-35.0, 382.4, 5], gamma: 5}}
  - {id: 15, path: {template: helix, offset_m: [-74.6, 391.1, 0]}, initial: {p_ned_m: [-84.6, 376.1, 10], gamma: 1}}
  - {id: 16, path: {template: helix, offset_m: [-123.0, 378.7, 0]}, initial: {p_ned_m: [-133.0, 363.7, -10], gamma: -3}}
  - {id: 17, path: {template: helix, offset_m: [-169.5, 360.3, 0]}, initial: {p_ned_m: [-179.5, 345.3, -5], gamma: 4}}
  - {id: 18, path: {template: helix, offset_m: [-213.3, 336.2, 0]}, initial: {p_ned_m: [-223.3, 321.2, 0], gamma: 0}}
  - {id: 19, path: {template: helix, offset_m: [-253.8, 306.8, 0]}, initial: {p_ned_m: [-263.8, 291.8, 5], gamma: -4}}
  - {id: 20, path: {template: helix, offset_m: [-290.2, 272.6, 0]}, initial: {p_ned_m: [-300.2, 257.6, 10], gamma: 3}}
  - {id: 21, path: {template: helix, offset_m: [-322.1, 234.0, 0]}, initial: {p_ned_m: [-332.1, 219.0, -10], gamma: -1}}
  - {id: 22, path: {template: helix, offset_m: [-348.9, 191.8, 0]}, initial: {p_ned_m: [-358.9, 176.8, -5], gamma: -5}}
  - {id: 23, path: {template: helix, offset_m: [-370.2, 146.6, 0]}, initial: {p_ned_m: [-380.2, 131.6, 0], gamma: 2}}
  - {id: 24, path: {template: helix, offset_m: [-385.6, 99.0, 0]}, initial: {p_ned_m: [-395.6, 84.0, 5], gamma: -2}}
  - {id: 25, path: {template: helix, offset_m: [-395.0, 49.9, 0]}, initial: {p_ned_m: [-405.0, 34.9, 10], gamma: 5}}
  - {id: 26, path: {template: helix, offset_m: [-398.1, 0.0, 0]}, initial: {p_ned_m: [-408.1, -15.0, -10], gamma: 1}}
  - {id: 27, path: {template: helix, offset_m: [-395.0, -49.9, 0]}, initial: {p_ned_m: [-405.0, -64.9, -5], gamma: -3}}
  - {id: 28, path: {template: helix, offset_m: [-385.6, -99.0, 0]}, initial: {p_ned_m: [-395.6, -114.0, 0], gamma: 4}}
  - {id: 29, path: {template: helix, offset_m: [-370.2, -146.6, 0]}, initial: {p_ned_m: [-380.2, -161.6, 5], gamma: 0}}
  - {id: 30, path: {template: helix, offset_m: [-348.9, -191.8, 0]}, initial: {p_ned_m: [-358.9, -206.8, 10], gamma: -4}}
  - {id: 31, path: {template: helix, offset_m: [-322.1, -234.0, 0]}, initial: {p_ned_m: [-332.1, -249.0, -10], gamma: 3}}
  - {id: 32, path: {template: helix, offset_m: [-290.2, -272.6, 0]}, initial: {p_ned_m: [-300.2, -287.6, -5], gamma: -1}}
  - {id: 33, path: {template: helix, offset_m: [-253.8, -306.8, 0]}, initial: {p_ned_m: [-263.8, -321.8, 0], gamma: -5}}
  - {id: 34, path: {template: helix, offset_m: [-213.3, -336.2, 0]}, initial: {p_ned_m: [-223.3, -351.2, 5], gamma: 2}}
  - {id: 35, path: {template: helix, offset_m: [-169.5, -360.3, 0]}, initial: {p_ned_m: [-179.5, -375.3, 10], gamma: -2}}
  - {id: 36, path: {template: helix, offset_m: [-123.0, -378.7, 0]}, initial: {p_ned_m: [-133.0, -393.7, -10], gamma: 5}}
  - {id: 37, path: {template: helix, offset_m: [-74.6, -391.1, 0]}, initial: {p_ned_m: [-84.6, -406.1, -5], gamma: 1}}
  - {id: 38, path: {template: helix, offset_m: [-25.0, -397.4, 0]}, initial: {p_ned_m: [-35.0, -412.4, 0], gamma: -3}}
  - {id: 39, path: {template: helix, offset_m: [25.0, -397.4, 0]}, initial: {p_ned_m: [15.0, -412.4, 5], gamma: 4}}
  - {id: 40, path: {template: helix, offset_m: [74.6, -391.1, 0]}, initial: {p_ned_m: [64.6, -406.1, 10], gamma: 0}}
  - {id: 41, path: {template: helix, offset_m: [123.0, -378.7, 0]}, initial: {p_ned_m: [113.0, -393.7, -10], gamma: -4}}
  - {id: 42, path: {template: helix, offset_m: [169.5, -360.3, 0]}, initial: {p_ned_m: [159.5, -375.3, -5], gamma: 3}}
  - {id: 43, path: {template: helix, offset_m: [213.3, -336.2, 0]}, initial: {p_ned_m: [203.3, -351.2, 0], gamma: -1}}
  - {id: 44, path: {template: helix, offset_m: [253.8, -306.8, 0]}, initial: {p_ned_m: [243.8, -321.8, 5], gamma: -5}}
  - {id: 45, path: {template: helix, offset_m: [290.2, -272.6, 0]}, initial: {p_ned_m: [280.2, -287.6, 10], gamma: 2}}
  - {id: 46, path: {template: helix, offset_m: [322.1, -234.0, 0]}, initial: {p_ned_m: [312.1, -249.0, -10], gamma: -2}}
  - {id: 47, path: {template: helix, offset_m: [348.9, -191.8, 0]}, initial: {p_ned_m: [338.9, -206.8, -5], gamma: 5}}
  - {id: 48, path: {template: helix, offset_m: [370.2, -146.6, 0]}, initial: {p_ned_m: [360.2, -161.6, 0], gamma: 1}}
  - {id: 49, path: {template: helix, offset_m: [385.6, -99.0, 0]}, initial: {p_ned_m: [375.6, -114.0, 5], gamma: -3}}
  - {id: 50, path: {template: helix, offset_m: [395.0, -49.9, 0]}, initial: {p_ned_m: [385.0, -64.9, 10], gamma: 4}}
