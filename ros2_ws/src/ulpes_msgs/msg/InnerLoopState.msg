# Internal signals of the inner loop, one per simulation step (for logging and plots).
# Joint arrays are ordered [shoulder, elbow].

# stamp = the stamp of the joint states this step answered.
std_msgs/Header header
# Name of the active control law (uptac, tde_smc, blf_smc, ipd, or a user's law).
string law
# theta_r: exoskeleton reference from the admittance filter (3.5)-(3.6), rad.
float64[2] reference_position
# d(theta_r)/dt, rad/s.
float64[2] reference_velocity
# d2(theta_r)/dt2, rad/s^2.
float64[2] reference_acceleration
# e = theta_e - theta_r (3.9), rad.
float64[2] tracking_error
# mu_el: lower funnel (3.11); the error must stay above -funnel_lower, rad.
float64[2] funnel_lower
# mu_eu: upper funnel (3.12); the error must stay below funnel_upper, rad.
float64[2] funnel_upper
# g_s: shifting function (3.14), dimensionless.
float64 shifting
# q: auxiliary-system state (3.13), N*m*s.
float64[2] auxiliary
# F_hat: time-delay estimate of the ultra-local model's lumped term (3.8), rad/s^2.
float64[2] lumped_estimate
# zeta_hat: adaptive bound of the TDE error (3.47), rad/s^2.
float64[2] adaptive_estimate
# tau_c: the law's torque before saturation, N*m.
float64[2] torque_unsaturated
# tau_m: the torque sent, after saturation (2.4), N*m.
float64[2] torque_saturated
# True where |e| reached the funnel this step (the barrier argument was clipped).
bool[2] funnel_violation
