# Three AUVs on concentric circles (radii 20, 25 and 30 m) holding a radial line abreast. The
# path parameter of each arc is arc length on the 25 m reference circle (reference_radius_m),
# so equal gammas are equal angles: coordinating gamma keeps the formation from shearing. v_L is
# then metres per second on the reference circle (0.25 m/s there, 0.2 and 0.3 m/s on the others).
name: concentric-arcs
duration_s: 300
seed: 1
rates: {control_hz: 10, plant_hz: 100}
coordination: {v_L: 0.25, a1: 1.0, a2: 1.6}
controller: {k_e: 800, delta1_m_s: -0.5, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}
vehicle_file: ../vehicles/sirene.yaml
graph:
  edges: [[1, 2], [2, 3]]
link: {model: periodic, period_s: 10, down_fraction: 0.5, phase_s: 2.5}
vehicles:
  - id: 1
    path: {type: arc, center_m: [0, 0, 10], radius_m: 20, reference_radius_m: 25}
    initial: {p_ned_m: [18, -6, 10], gamma: -8.0}    # its angle x 25 m (a circle has a closest point every lap)
  - id: 2
    path: {type: arc, center_m: [0, 0, 10], radius_m: 25, reference_radius_m: 25}
    initial: {p_ned_m: [24, -12, 10], gamma: -11.6}
  - id: 3
    path: {type: arc, center_m: [0, 0, 10], radius_m: 30, reference_radius_m: 25}
    initial: {p_ned_m: [29, -3, 10], gamma: -2.6}
