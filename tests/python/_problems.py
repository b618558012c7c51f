"""Problem files shared by the tests."""

# A rigid one-link arm: converges and verifies in a few iterations (cheap to solve and simulate).
RIGID = """
t_final = 1.0
set_points = 10
[arm]
[[arm.links]]
length = 1.0
mass_per_length = 1.0
EI = 300.0
modes = 0
hub_inertia = 0.1
[motors]
stall_torque = 4.0
no_load_speed = 20.0
[start]
q = [0.0]
[goal]
q = [1.0]
"""
