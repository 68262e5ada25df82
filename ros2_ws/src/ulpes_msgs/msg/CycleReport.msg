# Outer loop, once at the end of every rehabilitation cycle.

# stamp = sim time at which the cycle ended.
std_msgs/Header header
# Index of the cycle that ended, from 0.
uint32 cycle
# Sim time at which the cycle started, s.
float64 start_time
# k_d used for this cycle, s.
float64 duration
# tau_bar_a of this cycle (Eq. 3.2 input), in the unit of the chosen definition
# (percent for the assistance share, N*m for the mean torque).
float64 mean_assist
# Name of the tau_bar_a definition used (see ulpes_control.outer_loop).
string mean_assist_definition
# k_d chosen for the next cycle by the task performance function (3.2), s.
float64 next_duration
