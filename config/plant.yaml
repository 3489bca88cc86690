# Parameters of headneck_plant's plant_node (ROS 2 parameters file:
#   python -m headneck_plant.plant_node --ros-args --params-file config/plant.yaml).
# Units SI; joint order = JOINT_NAMES (headneck_common/conventions.py). Values marked "ours"
# are documented choices (no source gives a number for them: docs/references.md "Our choices").
/**:
  ros__parameters:
    body_file: ''              # '' = the installed body_50th_male.yaml
    timing_file: ''            # motor path: YAML with a top-level timing: section (none in it: no
                               #   delay); '' = the default model's (config/mpc.yaml's timing)
    dt: 0.005                  # s, paper: control step 0.005 s (200 Hz)
    substeps: 2                # RK4 steps per tick (ours; stable on the stiffest (yaw) mode)
    mode: realtime             # realtime | lockstep
    end_time: 0.0              # s of plant time, then exit 0; 0 = forever
    q0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # rad, initial joint angles (upright)
    max_torque: 100.0          # N m per joint, ours: far above the MPC bounds of +-20 N m (paper)
    max_linear_accel: 50.0     # m/s^2, |a| of /trunk/accel, ours (5 g)
    max_angular_accel: 100.0   # rad/s^2, |alpha| of /trunk/accel, ours
    perturbation_max_age: 0.05 # s, realtime: older perturbations are stale (ours: 10 ticks)
    command_max_age: 0.010     # s, realtime: late commands up to 2 ticks old are held (ours)
    require_perturbation: true # lockstep: wait for d_k too; realtime: count perturbation misses
    backend: auto              # compiled | casadi | auto (compiled, else casadi)
    marker_rate: 30.0          # Hz (rounded to whole ticks: every 7th tick = 28.6 Hz), 0 = off
    head_rate: 50.0            # Hz, head pose/twist for viewers (every 4th tick); 0 = off
    imu_rate: 100.0            # Hz, IMUs (every 2nd step: the sickness node's 0.01 s model step)
    tick_status_every: false   # tick status only for steps without a fresh command (policy, held)
    diagnostics_rate: 1.0      # Hz
    lockstep_resend_period: 1.0  # s without progress before the current tick is re-sent
    start_gate: true           # realtime: hold x_0 until the first command answers it
    perturbation_lookahead: 10 # ticks of early d kept for their tick (ours: the QoS depth)
    policy_law: receding       # realtime, u_k late: the MPC policy's first-row law (or plan)
    joint_states_topic: /headneck/joint_states
    odom_topic: /trunk/odom
    head_pose_topic: /headneck/head_pose
    head_twist_topic: /headneck/head_twist
    markers_topic: /headneck/markers
    torque_cmd_topic: /headneck/torque_cmd
    perturbation_topic: /trunk/accel
    plant_start_topic: /headneck/plant_start
