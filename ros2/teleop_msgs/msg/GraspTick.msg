# One servo tick of the whole-arm grasp (teleop-server, thesis Chapter 2) on the planar
# three-link WAM. Joint vectors are [q1, q2, q3] in the thesis' convention (rad); planar
# vectors are [x, y] in the arm's base frame (m).

# Simulated time t_k (s since the run started).
builtin_interfaces/Time stamp
# Tick index k, from 0.
uint64 tick
# Joint angles q and velocities dq/dt.
float64[3] q
float64[3] qd
# Desired joint trajectory q_d of (2.29) and its rate.
float64[3] q_d
float64[3] qd_d
# Joint tracking error e1 = q_d - q (2.31).
float64[3] e1
# Joint torques applied (N m), after the actuators' limits.
float64[3] tau
# End effector X_6 and its desired position X_d of (2.12).
float64[2] x_ee
float64[2] x_d
# The six points of (2.18), in the scenario's point order (by default proximal to distal:
# mid 1, elbow, mid 2, wrist, mid 3, end effector), as [x1, y1, ..., x6, y6].
float64[12] points
# beta_i of (2.34) per point (m^2), their norm (the stop rule's measure), and y_a of (2.18).
float64[6] beta
float64 beta_norm
float64 y_a
# Per link: depth of its centre line inside the contact radius (m; <= 0 free) and the normal
# force the object exerts on it (N). Unknown to the controller.
float64[3] depth
float64[3] contact_force
# The stop rule has fired (dX_d/dt = 0 from then on).
bool stopped
