# The coordination signals of a teleop session's law (thesis Chapter 4).
std_msgs/Header header
# Master tracking error e11 = xi - x_m and coordination error e12 = x_m - x_s (m; z = 0).
geometry_msgs/Vector3 e11
geometry_msgs/Vector3 e12
# The force estimate F_hat (N; UMIF: its four entries, MIF: the first two).
float64[4] f_hat
# The passivity integral (J).
float64 passivity
bool assist
bool watchdog
bool safe_state
# When the servo tick that computed this started: this host's CLOCK_MONOTONIC (ns).
uint64 servo_stamp_ns

