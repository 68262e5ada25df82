# Outer loop -> inner loop (and the plant's patient model), one per simulation step.
# Joint arrays are ordered [shoulder, elbow].

# stamp = the stamp of the patient joint state this reference was computed from.
std_msgs/Header header
# Index of the rehabilitation cycle (one revolution of the path), counted from 0.
uint32 cycle
# k_d: duration of the current cycle, s (Eq. 3.2; held for the whole cycle).
float64 cycle_duration
# Time since the start of the current cycle, s.
float64 cycle_time
# P_d: desired endpoint of the patient's arm in the arm plane, m (Eq. 3.1; z = 0).
geometry_msgs/Point endpoint_desired
# theta_d: desired patient joint angles, rad (inverse kinematics of P_d).
float64[2] position
# d(theta_d)/dt, rad/s.
float64[2] velocity
# d2(theta_d)/dt2, rad/s^2.
float64[2] acceleration
# tau_da: desired assistive torque from the impedance law (3.4), N*m.
float64[2] assist_torque
