# flma_ros defaults: the single source of every parameter's default value.
#
# "Robust Multi-Performances Control for Four-Link Manipulator Arm",
# Section 2 (arm), Sections 3-4 (controller), Section 5 (baselines).
# Usable as  ros2 run flma_ros <exe> --ros-args --params-file config/flma.yaml
# Everything is in the "/**" block, which applies to every node: each node
# takes the parameters it uses and ignores those of the package's other
# nodes. (A -p NAME:=VALUE after --params-file overrides a "/**" entry; it
# would not override a node-specific block.) What each parameter means, its
# unit and its constraints: <exe> --help, or ros2 param describe.
/**:
  ros__parameters:
    # -- every node ---------------------------------------------------------
    # The arm: empty robot_description and urdf_path mean the packaged FLMA
    # with its closed-form model; empty joint_names: every movable joint.
    robot_description: ''
    urdf_path: ''
    joint_names: []
    # Period of /diagnostics [s] (and of the controller's watchdog).
    diagnostics_period: 0.2

    # -- plant and controller -----------------------------------------------
    # Control and integration rate [Hz]: the control period is 1 / rate.
    rate: 1000.0
    # Torques are clipped to +-effort_limit [N m] per joint (0: the URDF's
    # <limit effort>; a joint with neither is refused unless unlimited_effort).
    effort_limit: [0.0]
    unlimited_effort: false
    # A joint speed [rad/s] or position [rad, m] beyond these is not physical.
    max_speed: 1000.0
    max_position: 1000.0
    # Scheduling: SCHED_FIFO priority (0: the default scheduler), CPUs (empty: any).
    realtime_priority: 0
    cpu_affinity: []
    arm:
      # Section 2: l_i = 1 m, r_i = 0.25 m, m_i = 1 kg, I_i = 1 kg m^2, g = 9.8.
      # I_i is the link's moment of inertia about its centre of mass, the
      # same about every axis (isotropic), as the paper's scalar I_i implies.
      link_lengths: [1.0, 1.0, 1.0, 1.0]
      com_distances: [0.25, 0.25, 0.25, 0.25]
      masses: [1.0, 1.0, 1.0, 1.0]
      inertias: [1.0, 1.0, 1.0, 1.0]
      gravity: 9.8
    disturbance:
      # none | paper (theta_noise = amplitude sin(frequency t + phase) added to
      # x1' and x3' of x = [th1, th1', th2, th2', ...], eqs. 111-112): what the
      # plant applies and the controller's theorem assumes.
      type: none
      amplitude: 1.0
      frequency: 1.0
      phase: 0.0
      channels: [0, 2]

    # -- controller ---------------------------------------------------------
    controller:
      # feedback_linearization | fuzzy | lqr | pd | sliding_mode
      method: feedback_linearization
      # eqs. (161)-(165): u_v = y_dot - (alpha / eps) (sigma - y).
      eps: 0.01
      alpha: [50.0]
      # continuous: alpha / eps as printed (unstable at 1 kHz for eps = 0.01);
      # exact: (1 - exp(-alpha T / eps)) / T, the sampled-data gain.
      discretization: exact
      # sigma: sigma = theta + theta_dot tracks y (the paper); position: theta tracks y.
      target: sigma
      # k(eps) = k_gain sqrt(eps): 20000 as eq. (203) prints it; Section 4's text says 2000,
      # but its printed H12 = -0.1 eps^(-1/4) follows only from 20000 (docs/model.md).
      k_gain: 20000.0
      # The URDF's <dynamics damping friction> in the model the law cancels (none in the
      # FLMA's); Coulomb friction as F_c tanh(q_dot / friction_smoothing) [rad/s].
      model_damping: true
      model_friction: true
      friction_smoothing: 0.001
      # At an effort limit: scale the virtual input (the linearization holds, slowed) | clip.
      saturation: scale
      # The offset term (integral action on sigma - y, not in the paper): rate 0 = off.
      integral:
        rate: 0.0
        limit: 0.5
      reference:
        # constant | sinusoid | sampled
        type: constant
        # Section 3: y_track^i = pi / 6 for every joint.
        value: [0.5235987755982988]
        amplitude: [0.5]
        frequency: [1.0]
        phase: [0.0]
        offset: [0.0]
        times: []
        positions: []
      # Baselines (Section 5 and the approaches the paper replaces).
      fuzzy:
        error_scale: [1.0]
        rate_scale: [2.0]
        torque_scale: [100.0]
        gravity_compensation: true
        resolution: 241
      lqr:
        position_weight: 100.0
        velocity_weight: 10.0
        effort_weight: 1.0
      pd:
        kp: [100.0]
        kd: [20.0]
      # Chattering reference: u_v = y_dot - gain sign(sigma - y) on the paper's sigma
      # (gain [rad/s] above the disturbance's bound 1 on sigma_dot); boundary_layer 0: pure sign.
      sliding_mode:
        gain: [5.0]
        boundary_layer: 0.0
      # Realtime: answer state k with the torque for period k + h, predicted with the
      # controller's model (auto: h from the lag the plant reports; fixed: max_horizon).
      prediction:
        mode: auto
        max_horizon: 50
    delay: 0
    watchdog_timeout: 0.5
    watchdog_action: stop
    safe_torque: [0.0]
    # Trajectories on /controller/joint_trajectory (docs/control.md): a start up to
    # start_tolerance [s] in the past starts now; per joint path and goal errors
    # |theta - y| [rad] (0: not checked); goal_time [s] after the last point (0: no limit).
    trajectory:
      start_tolerance: 0.1
      path_tolerance: [0.0]
      goal_tolerance: [0.05]
      goal_time: 0.0
    # The controller is a managed node: active (configured and activated at start) |
    # unconfigured (ros2 lifecycle set /controller configure, then activate).
    start_state: active

    # -- plant --------------------------------------------------------------
    # model: the controller's own kind of model (closed form, or Pinocchio for a
    # URDF); mujoco: MuJoCo on the same URDF, with the effects below.
    engine: model
    mujoco:
      integrator: RK4
      damping: []
      friction: []
      armature: [0.0]
      joint_limits: false
    mode: realtime
    duration: 0.0
    # eq. (160): x(0) = [1 0 1 0 1 0 1 0], in joint order (theta_i, theta_dot_i).
    initial_position: [1.0]
    initial_velocity: [0.0]
    # RK4 steps per control period.
    substeps: 1
    uncertainty: 0.0
    wait_for_subscribers: 1
    start_delay: 0.5
    # Realtime: the answer to state k is used for period k when it arrives within
    # command_deadline [s] (0.8 of the 1 ms period); 0: always one period late.
    command_deadline: 0.0008
    command_timeout: 0.1
    timeout_action: brake

    # -- monitor ------------------------------------------------------------
    bag_path: 'runs/{utc}/bag'
    storage: mcap
    stale_timeout: 0.5
    nice: 5
    attractor_tolerance: 0.001
    bag_time: stamp
    record_clock: false
