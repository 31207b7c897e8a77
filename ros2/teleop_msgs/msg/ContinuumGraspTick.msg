# One control tick of the continuum robot's whole-arm grasp (teleop-server, thesis Chapter 3:
# the planner (3.11)-(3.20) and the RISE/NN joint law (3.25)-(3.34)). Joint vectors are the
# nine actuator lengths (cm), section 1 (actuators 1-3), then 2, then 3; pressures in psi;
# plane coordinates are (y, z) of the base frame in cm.

# Simulated time t_k (s since the run started).
builtin_interfaces/Time stamp
# Tick index k, from 0.
uint64 tick
# false during the approach to the start pose, true once the planner drives the arm.
bool grasping
# Actuator lengths q, their rates (cm/s), the desired lengths q_d, e1 = q_d - q (3.22).
float64[9] q
float64[9] qd
float64[9] q_d
float64[9] e1
# The pressures the valves delivered (psi, within 0..130).
float64[9] u
# Frobenius norm of the network's weight estimate W_hat.
float64 w_norm
# End effector X_6 and the field's desired position X_d (3.13).
float64[2] x_ee
float64[2] x_d
# The six points of (3.37) (section midpoints and ends, base to tip) as y1, z1, ..., y6, z6,
# their beta_i (cm^2), the norm of beta, and the repulsion y_a (3.16).
float64[12] points
float64[6] beta
float64 beta_norm
float64 y_a
# The deepest backbone sample inside the contact radius (cm; <= 0: clear by that much), the
# samples touching, how far the body lies along the object (rad), the total normal force
# (psi cm^2, about 0.69 N each), and the largest distance of a point from the grasp plane (cm).
float64 depth
uint32 touching
float64 wrap
float64 contact_force
float64 out_of_plane
# Actuators whose command sat(U) clipped, whether the stop rule has fired, and whether the
# valves limited a commanded pressure (to 0 or 130 psi).
uint32 saturated
bool stopped
bool limited
