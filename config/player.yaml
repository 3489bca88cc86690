# Parameters of the perturbation player node (ROS 2 params file; see player_node.py for the
# descriptors). Units: Hz, s.
perturbation_player:
  ros__parameters:
    profile: ap_0p3_4p0          # name in config/profiles, or a path (csv/bag: the file)
    source: synth                # synth | csv | bag
    bag_topic: /trunk/accel      # AccelStamped topic read from a bag source
    rate: 200.0                  # Hz: the stack's tick, dt = 5 ms (paper)
    source_rate: 0.0             # Hz: required CSV/bag rate, 0 = any uniform rate (resampled)
    mode: realtime               # realtime | lockstep (lockstep also needs use_sim_time: true)
    wait_for_subscribers: 0      # start once this many subscribers are matched
    at_end: zeros                # zeros | hold | loop after the profile
    exit_on_end: false           # exit when the profile has finished
    n_periods: 0                 # multisine periods override, 0 = as in the profile
    start_time: 0.0              # s, lockstep: sim time at which the profile starts
    frame_id: world              # frame of the published accelerations
    lookahead: 1                 # lockstep: also send d_{k+1} on /clock t_k (off crit. path)
    wait_for_plant: false        # realtime: d = 0 until the plant started (stack.yaml: true)
    plant_start_topic: /headneck/plant_start
