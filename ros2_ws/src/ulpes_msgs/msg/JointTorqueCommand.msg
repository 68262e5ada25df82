# Motor torque command for the exoskeleton joints, inner loop -> plant.
# Joint arrays are ordered [shoulder, elbow].

# stamp = the stamp of the exoskeleton joint state this command answers (lock-step key).
std_msgs/Header header
# tau_c: commanded motor torque before the plant's saturation (2.4), N*m.
float64[2] effort
