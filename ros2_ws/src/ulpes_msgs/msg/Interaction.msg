# Plant -> everyone: the torques exchanged at simulation step k, published once the
# step's commands are applied (same stamp as the joint states of step k).
# Joint arrays are ordered [shoulder, elbow].

# stamp = the stamp of the joint states of step k.
std_msgs/Header header
# tau_a = tau_s: strap torque delivered to the patient (2.3), N*m.
float64[2] assist_torque
# tau_p: the patient's voluntary muscle torque (3.3), N*m (tremor not included).
float64[2] muscle_torque
# Tremor torque added to the patient's joints (Case 3), N*m.
float64[2] tremor_torque
# P_p: endpoint of the patient's arm in the arm plane, m (z = 0).
geometry_msgs/Point endpoint
# tau_m: motor torque applied to the exoskeleton after the plant's saturation (2.4), N*m.
float64[2] motor_torque
# k_m: the patient's movement capability (3.3), dimensionless in (0, 1].
float64 movement_capability
# False when the plant used the safe command (zero torque) at this step.
bool command_accepted
