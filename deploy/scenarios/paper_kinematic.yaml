# The paper's mission (section V: three helices, graph 1-2-3, 75 % periodic outage) flown by
# autopilot-stabilised vehicles: the kinematic PF law commands surge speed, vertical speed and
# yaw rate (vehicle_agent/kinematic_law.py); the plant is our MAVLink vehicle in velocity mode
# (cpf launch --plant mavlink-velocity) or ArduSub in GUIDED.
extends: paper.yaml
name: paper_kinematic
vehicle_file: ../vehicles/kinematic_auv.yaml
