# flma_ros defaults: the single source of the paper's settings.
#
# "Robust Multi-Performances Control for Four-Link Manipulator Arm",
# Section 2 (arm), Sections 3-4 (controller), Section 5 (baselines).
# Usable as  ros2 run flma_ros <exe> --ros-args --params-file config/flma.yaml
# The "/**" block applies to every node: the plant, the controller and the
# monitor all see the same arm, rate, controller and disturbance settings.
/**:
  ros__parameters:
    arm:
      # Section 2: l_i = 1 m, r_i = 0.25 m, m_i = 1 kg, I_i = 1 kg m^2, g = 9.8.
      # I_i is the link's moment of inertia about its centre of mass, the
      # same about every axis (isotropic), as the paper's scalar I_i implies.
      link_lengths: [1.0, 1.0, 1.0, 1.0]
      com_distances: [0.25, 0.25, 0.25, 0.25]
      masses: [1.0, 1.0, 1.0, 1.0]
      inertias: [1.0, 1.0, 1.0, 1.0]
      gravity: 9.8
    joint_names: [joint1, joint2, joint3, joint4]
    # Control and integration rate [Hz]: the control period is 1 / rate.
    rate: 1000.0
    controller:
      # feedback_linearization | fuzzy | lqr | pd | sliding_mode
      method: feedback_linearization
      # eqs. (161)-(165): u_v = y_dot - (alpha / eps) (sigma - y).
      eps: 0.01
      alpha: 50.0
      # continuous: alpha / eps as printed (unstable at 1 kHz for eps = 0.01);
      # exact: (1 - exp(-alpha T / eps)) / T, the sampled-data gain.
      discretization: exact
      # sigma: sigma = theta + theta_dot tracks y (the paper); position: theta tracks y.
      target: sigma
      # k(eps) = k_gain sqrt(eps): 20000 as eq. (203) prints it; Section 4's text says 2000,
      # but its printed H12 = -0.1 eps^(-1/4) follows only from 20000 (docs/model.md).
      k_gain: 20000.0
      reference:
        # constant | sinusoid (amplitude, frequency, phase, offset)
        type: constant
        # Section 3: y_track^i = pi / 6 for every joint.
        value: [0.5235987755982988, 0.5235987755982988, 0.5235987755982988, 0.5235987755982988]
      # Baselines (Section 5 and the approaches the paper replaces).
      fuzzy:
        error_scale: 1.0
        rate_scale: 2.0
        torque_scale: 100.0
        gravity_compensation: true
        resolution: 241
      lqr:
        position_weight: 100.0
        velocity_weight: 10.0
        effort_weight: 1.0
      pd:
        kp: 100.0
        kd: 20.0
      # Chattering reference: u_v = y_dot - gain sign(sigma - y) on the paper's sigma
      # (gain [rad/s] above the disturbance's bound 1 on sigma_dot); boundary_layer 0: pure sign.
      sliding_mode:
        gain: 5.0
        boundary_layer: 0.0
    disturbance:
      # none | paper (theta_noise = amplitude sin(frequency t) on x1' and x3', eqs. 111-112)
      type: none
      amplitude: 1.0
      frequency: 1.0

plant:
  ros__parameters:
    # eq. (160): x(0) = [1 0 1 0 1 0 1 0], in joint order (theta_i, theta_dot_i).
    initial_position: [1.0, 1.0, 1.0, 1.0]
    initial_velocity: [0.0, 0.0, 0.0, 0.0]
    # RK4 steps per control period.
    substeps: 1
