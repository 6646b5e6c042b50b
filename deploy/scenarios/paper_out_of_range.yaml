# Vehicle 3 leaves: it follows a straight line away from the helices of 1 and 2 (triangle graph)
# and drops out of acoustic range (max_range_m) of both; 1 and 2 keep coordinating, the links
# to 3 are lost ('range' in the link events) and alpha_hat, T0 count the disconnection.
extends: paper.yaml
name: paper_out_of_range
duration_s: 300
controller: {k_e: 800, delta1_m_s: -0.6, K_phi_scale: 0.2, K_z_scale: 1.0, kappa: 2000}  # the line needs |delta1| > 0.53
graph:
  edges: [[1, 2], [1, 3], [2, 3]]
link:
  model: always
  channel: {modulation: bpsk, bit_rate_bps: 256, max_range_m: 60}
  mac: {type: tdma, slot_s: 2.0, guard_s: 0.5}
vehicles:
  - id: 1
    path: {template: helix, offset_m: [0, 0, -10]}
    initial: {p_ned_m: [5, -10, -5]}
  - id: 2
    path: {template: helix, offset_m: [0, 0, -5]}
    initial: {p_ned_m: [5, -15, 0]}
  - id: 3
    path: {type: line, start_m: [5, 46, 5], direction: [0.0, -1.0, 0.0]}   # p_d(66) = (5, -20, 5)
    initial: {p_ned_m: [5, -20, 5], gamma: 66}
