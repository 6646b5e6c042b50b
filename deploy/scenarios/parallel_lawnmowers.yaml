# Three AUVs abreast, 5 m apart, each flying its own lawnmower (legs 40 m, North then South) with
# turn radii 10, 15 and 20 m (spacing_m 20, 30, 40), the first turns concentric. The path
# parameter of each is metres along one reference pattern (legs of 40 m, turns of 15 m radius:
# reference_leg_length_m, reference_turn_radius_m), so equal gammas are the same fraction of the
# same leg or the same angle of the same turn: coordinating gamma keeps the line abreast through
# the turn. v_L is then metres per second on the reference (0.3 m/s on the legs; 0.2, 0.3 and
# 0.4 m/s in the turns). Without the references the wider turns fall back pi (20 - 10) = 31 m.
name: parallel-lawnmowers
duration_s: 420
seed: 1
rates: {control_hz: 10, plant_hz: 100}
coordination: {v_L: 0.3, a1: 1.0, a2: 1.6}
controller: {k_e: 800, delta1_m_s: -0.5, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}
vehicle_file: ../vehicles/sirene.yaml
graph:
  edges: [[1, 2], [2, 3]]
link: {model: always}
vehicles:
  - id: 1
    path: {type: lawnmower, origin_m: [0, 10, 10], leg_length_m: 40, spacing_m: 20, n_legs: 3,
           reference_leg_length_m: 40, reference_turn_radius_m: 15}
    initial: {p_ned_m: [-3, 11, 10], gamma: 0.0}
  - id: 2
    path: {type: lawnmower, origin_m: [0, 5, 10], leg_length_m: 40, spacing_m: 30, n_legs: 3,
           reference_leg_length_m: 40, reference_turn_radius_m: 15}
    initial: {p_ned_m: [-1, 4, 10], gamma: 0.0}
  - id: 3
    path: {type: lawnmower, origin_m: [0, 0, 10], leg_length_m: 40, spacing_m: 40, n_legs: 3,
           reference_leg_length_m: 40, reference_turn_radius_m: 15}
    initial: {p_ned_m: [-4, -1, 10], gamma: 0.0}
