# One servo tick of a 3-D teleoperation session (teleop-server, thesis Chapter 4 in n = 3):
# the 3-DOF desk device as master, the 4-DOF WAM as slave. Task-space vectors are [x, y, z]
# in the task frame (m, N); joint vectors in the models' URDF convention (rad, N m).

# Simulated time t_k (s since the run started).
builtin_interfaces/Time stamp
# Tick index k, from 0.
uint64 tick
# Master joints and their rates.
float64[3] q_m
float64[3] qd_m
# Slave joints and their rates.
float64[4] q_s
float64[4] qd_s
# Tool positions and velocities of master and slave.
float64[3] x_m
float64[3] xd_m
float64[3] x_s
float64[3] xd_s
# Operator force F_H on the master; environment force F_E on the slave (a wrist sensor's).
float64[3] f_h
float64[3] f_e
# Task-space control forces T1 (master) and T2 (slave).
float64[3] t1
float64[3] t2
# Joint torques applied: tau_m = J_m^T T1, tau_s = J_s^T T2 plus the null-space posture term.
float64[3] tau_m
float64[4] tau_s
# Errors e11 = xi - x_m (tracking) and e12 = x_s - x_m (coordination).
float64[3] e11
float64[3] e12
# The master's desired trajectory xi (xi_d for MIF, xi_1 for UMIF).
float64[3] xi
# The passivity integral P(t) of (4.6) (J).
float64 passivity
# The slave tool's deepest penetration into the virtual environment (m; 0 when free).
float64 depth
# The assist (gamma = 1) was on.
bool assist
