# One control tick of the continuum robot's joint-tracking experiment (teleop-server, thesis
# Chapter 3). Joint vectors are the nine actuator lengths, section 1 (actuators 1-3), then
# section 2, then 3, in cm; pressures in psi.

# Simulated time t_k (s since the run started).
builtin_interfaces/Time stamp
# Tick index k, from 0.
uint64 tick
# Actuator lengths q, their rates dq/dt (cm/s), and the desired trajectory q_d of the
# experiment section.
float64[9] q
float64[9] qd
float64[9] q_d
# Joint tracking error e1 = q_d - q (3.22).
float64[9] e1
# The pressures the valves delivered (psi, within 0..130).
float64[9] u
# The neural network's output f_hat (3.26), zero without one.
float64[9] f_hat
# Frobenius norms of the weight estimates W_hat and V_hat.
float64 w_norm
float64 v_norm
# The valves limited at least one commanded pressure (to 0 or 130 psi).
bool limited
