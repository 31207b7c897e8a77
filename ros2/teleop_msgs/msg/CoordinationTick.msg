# One servo tick of a teleoperated master+slave session (teleop-server, MIF/UMIF laws).
# Everything is sampled at t_k, except the control outputs, which are held over [t_k, t_k+1).
# Task-space vectors are planar [x, y] in the arm's base frame; joint vectors are
# [joint 1, joint 4] of the two-link WAM.

# Simulated time t_k of the samples (s since the session started, to the nanosecond).
builtin_interfaces/Time stamp
# Tick index k, from 0; t_k = k h with h = 1 / servo rate.
uint64 tick
# Master joint angles q_m (rad).
float64[2] q_m
# Master joint velocities dq_m/dt (rad/s).
float64[2] qd_m
# Slave joint angles q_s (rad).
float64[2] q_s
# Slave joint velocities dq_s/dt (rad/s).
float64[2] qd_s
# Master end-effector position x_m (m).
float64[2] x_m
# Master end-effector velocity dx_m/dt (m/s).
float64[2] xd_m
# Slave end-effector position x_s (m).
float64[2] x_s
# Slave end-effector velocity dx_s/dt (m/s).
float64[2] xd_s
# Operator's force F_H on the master's handle (N).
float64[2] f_h
# Environment's force F_E on the slave's end effector (N).
float64[2] f_e
# Task-space control force T_1 on the master (N).
float64[2] t1
# Task-space control force T_2 on the slave (N).
float64[2] t2
# Master joint torques applied, tau_m = J_m^T T_1 (N m), held over the tick.
float64[2] tau_m
# Slave joint torques applied, tau_s = J_s^T T_2 (N m), held over the tick.
float64[2] tau_s
# Master tracking error e11 = xi - x_m (m).
float64[2] e11
# Coordination error e12 = x_s - x_m (m).
float64[2] e12
# The master's desired trajectory xi: xi_d of (4.20) for MIF, xi_1 of (4.48) for UMIF (m).
float64[2] xi
# The whole desired trajectory xi_d: [xi, 0, 0] for MIF, [xi_1; xi_2] for UMIF (m).
float64[4] xi_full
# Force observer F_hat of (4.61) (N); zero for MIF.
float64[4] f_hat
# Passivity integral P(t_k) of (4.6), int (dx_m/dt . F_H + dx_s/dt . F_E) dt (J).
float64 passivity
# Whether the assist (the velocity field) was on for this tick.
bool assist
# Served sessions: the master sample was held (late or lost) this tick, not a new one.
bool held
# Served sessions: no master input for the watchdog timeout.
bool watchdog
# Served sessions: the safe state (law frozen, master force ramped to zero, slave holding),
# or re-synchronising out of it. Headless runs record all three as false.
bool safe_state
