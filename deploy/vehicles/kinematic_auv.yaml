# An autopilot-stabilised AUV (ArduSub GUIDED, or our MAVLink vehicle's velocity mode) flown by
# the kinematic PF law (control: kinematic, vehicle_agent/kinematic_law.py): the agent commands
# surge speed, vertical speed and yaw rate; the autopilot tracks them. The body below is the
# Sirene's (DERIVED, see sirene.yaml): the schema keeps it for the plant's dynamic mode; the
# kinematic law does not read it. The limits are of the order ArduSub flies a BlueROV2 at.
# Frames: body {B} x forward, y starboard, z down, origin at the centre of mass.
name: kinematic-auv
dry_mass_kg: 3400.0            # m; W = m g
gravity_m_s2: 9.81
displaced_mass_kg: 3400.0      # rho * volume; B = displaced_mass * g. 3435 kg is the
                               # ellipsoid's; the default is neutral (W = B), see the note.
M_kg: [3782.0, 5161.0, 7788.0]             # diag(m11, m22, m33), rigid body + added mass
J_kg_m2: [726.0, 5375.0, 3978.0]           # diag(J11, J22, J33), rigid body + added inertia
D_lin_N_s_m: [50.0, 200.0, 300.0]          # X_u, Y_v, Z_w
D_quad_N_s2_m2: [130.0, 1300.0, 2060.0]    # X_|u|u, Y_|v|v, Z_|w|w
Dw_lin_N_m_s: [300.0, 800.0, 500.0]        # K_p, M_q, N_r
Dw_quad_N_m_s2: [50.0, 2800.0, 1750.0]     # K_|p|p, M_|q|q, N_|r|r
r_B_m: [0.0, 0.0, -0.05]                   # centre of buoyancy in {B} (above the CM)
limits:
  tau_u_N: 2000.0          # surge force |tau_u| <= this
  tau_q_N_m: 20000.0       # pitch torque
  tau_r_N_m: 20000.0       # yaw torque
control: kinematic
kinematic:
  k_1_s: 0.2               # decay rate of the control point's error [1/s]
  lookahead_m: 1.0         # control point this far ahead of the centre [m] (the along-track lag)
  u_max_m_s: 1.0           # surge-speed limit [m/s]
  w_max_m_s: 0.5           # vertical-speed limit [m/s]
  r_max_rad_s: 0.5         # yaw-rate limit [rad/s]
  tau_v_s: 0.5             # our vehicle's velocity tracker: time constant [s]
  tau_r_s: 0.3             # its yaw-rate tracker [s]
