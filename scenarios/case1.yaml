# Case 1 of the paper (Sect. 4.1): circle, k_m ramp, input limits 20/10 N*m, Case-1 funnels,
# T_d = T_s = 0.5 s. UPTAC by default; run_sim.py --law tde_smc|blf_smc for the comparison.
# A ROS 2 parameter file: one section per node (and /** for all). Every parameter is declared,
# with description, unit and range, by its node (python3 scripts/start_node.py NAME, or the
# tables in ros2_ws/src/*/doc/*.md); values left out take the node's defaults.
/**:
  ros__parameters:
    use_sim_time: true

plant:
  ros__parameters:
    use_sim_time: false   # the plant owns /clock
    mode: lockstep
    duration: 40.0
    seed: 0
    physics.dt: 0.001
    exo.torque_limit: [20.0, 10.0]          # mu_tau (2.4)
    exo.armature: [1.0, 1.0]                 # J_r, docs/model.md
    strap.stiffness: [200.0, 200.0]          # K_s (2.3)
    strap.damping: [20.0, 20.0]              # B_s (2.3)
    patient.stiffness: [85.0, 85.0]          # K_p (3.3)
    patient.damping: [15.5, 15.5]            # B_p (3.3)
    patient.capability_times: [0.0, 6.0, 24.0]   # k_m: 0.1 until 6 s, +0.05/s, 1 from 24 s
    patient.capability_values: [0.1, 0.1, 1.0]
    initial.mode: endpoint_offset            # theta_p(0) = IK(P_d(0)) + offset, theta_e(0) = theta_p(0)
    initial.endpoint: [0.5, 0.0]
    initial.offset: [0.01, -0.01]

outer_loop:
  ros__parameters:
    trajectory.name: circle                  # (3.1): centre (0.35, 0) m, radius 0.15 m
    trajectory.centre: [0.35, 0.0]
    trajectory.radius: 0.15
    impedance.stiffness: [106.25, 106.25]    # K_a = 1.25 K_p (3.4)
    impedance.damping: [19.375, 19.375]      # B_a = 1.25 B_p
    task.k_min: 3.0                          # (3.2)
    task.k_max: 6.0
    task.zeta1: 0.07692307692307693          # 1/13
    task.zeta2: 55.0
    task.mean_assist_definition: assistance_share

inner_loop:
  ros__parameters:
    law: uptac
    tde.alpha: 1.0
    tde.delay: 0.001
    model.torque_limit: [20.0, 10.0]
    model.strap_stiffness: [200.0, 200.0]
    model.strap_damping: [20.0, 20.0]
    funnel.predefined_time: 0.5              # T_d
    funnel.lower_initial_excess: [0.002, 0.003]   # mu_0l (3.11, docs/errata.md#e1)
    funnel.lower_final: [0.00075, 0.0005]         # mu_inf_l
    funnel.upper_initial_excess: [0.003, 0.002]   # mu_0u (3.12)
    funnel.upper_final: [0.0005, 0.0005]          # mu_inf_u
    shifting.time: 0.5                       # T_s
    shifting.offset: 0.01                    # c
    auxiliary.phi: [100.0, 100.0]
    uptac.p: 1.0
    uptac.sigma: 1.0
    uptac.r1: 1.0
    uptac.epsilon: 0.1111111111111111        # 1/9
    uptac.lambda0: [10.0, 10.0]
    uptac.eta: 1.0
    tde_smc.r1: 50.0
    tde_smc.r2: 1.0
    tde_smc.sigma: 0.25
    tde_smc.mu1: 100.0
    tde_smc.mu2: 10.0
    tde_smc.beta: 0.8
    blf_smc.r1: 1.0
    blf_smc.r2: 0.8888888888888888
    blf_smc.r3: 0.7777777777777778
    blf_smc.a: 1.0
    blf_smc.input_gain: 1.0
    blf_smc.switching_gain: 10.0
    ipd.kp: 4000.0
    ipd.kd: 50.0

recorder:
  ros__parameters:
    bag.compression: zstd
