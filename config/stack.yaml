# The whole trial for launch_trial (headneck_bringup.launcher; field reference in
# src/headneck_bringup/headneck_bringup/stack.py). Units: s. Placeholders in parameter values:
# ${duration} ${profile} ${source} ${mode} ${bag_dir} ${record} ${subscribers:/topic}.
stack:
  mode: realtime                 # realtime | lockstep (docs/architecture.md "One tick")
  duration: null                 # s; null = the perturbation profile's length
  profile: ap_0p3_2p0            # config/profiles/<name>.yaml (perturbation_player)
  output_dir: runs               # default bag: runs/<UTC time>_<mode> (--bag-dir overrides)
  # s without progress, ours: a node that compiles (a configuration the set-up did not
  # compile) reports it on /headneck/startup, and every report restarts this deadline
  startup_timeout: 60.0
  # real time: above this fraction of deadline misses the run did not keep up (exit 3):
  # the bag then shows the policy follower more than the model (ours: 1 %)
  max_deadline_misses: 0.01
  shutdown_timeout: 10.0         # s, ours: per escalation step SIGINT -> SIGTERM -> SIGKILL
  environment:
    # Fast DDS profiles (see the file): UDP on 127.0.0.1 only, no shared memory, 100 ms writer
    # heartbeats. SYSTEM_DEFAULT: rmw_fastrtps keeps the file's transports (LOCALHOST would
    # replace them with its own UDP + shared memory); the file keeps discovery on this machine.
    # ${stack_dir}: this file's directory.
    FASTRTPS_DEFAULT_PROFILES_FILE: ${stack_dir}/fastdds_profiles.xml
    ROS_AUTOMATIC_DISCOVERY_RANGE: SYSTEM_DEFAULT
  # The launcher itself (all its threads, once the nodes are started): off the tick path's CPU
  # and below the player. Left to the kernel, it ran on CPU 1 between the plant and the MPC;
  # at nice 0 on CPU 0 its bursts (~10 ms) delayed the player (perf sched, 2 cores).
  scheduling: {nice: 10, cpus: [0]}
  # Real-time priorities and locked memory of the nodes (their `fifo`, `threads: {pattern:
  # {fifo: N}}` and `mlockall` below); --realtime-scheduling on|off overrides. Refused (no
  # CAP_SYS_NICE / RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK without CAP_IPC_LOCK): one warning, the
  # trial runs without. Measured: docs/performance.md.
  realtime_scheduling: true
  # Tick 0 once every node is idle: the CPU share of each node over consecutive 0.5 s windows
  # changed by <= 5 % of a CPU and none uses > 90 % (ours: the nodes' start-up work, imports
  # and first allocations, is over before tick 0); at least 1 s, at most 10 s of waiting
  # (then it starts anyway, said so).
  warm_start: {window: 0.5, tolerance: 0.05, busy: 0.9, min_wait: 1.0, timeout: 10.0}
  record:
    enabled: true
    # The canonical record at every tick (perturbation, state, command, torque source) and
    # what viewers replay at the rates the plant sends it (head pose and twist 50 Hz,
    # markers 30 Hz). Head kinematics and IMUs at every tick are functions of the recorded
    # state, torque and perturbation: the report and the sickness command compute them from
    # it with the plant's own functions. Not /headneck/head_imu, /trunk/imu (the sickness
    # node's input; add them here to record them) nor /headneck/mpc_policy (best effort).
    topics: [/trunk/accel, /headneck/joint_states, /trunk/odom, /headneck/torque_cmd,
             /headneck/head_pose, /headneck/head_twist, /headneck/markers, /diagnostics,
             /clock, /headneck/plant_start, /headneck/tick_status, /headneck/sickness]
    parameters:
      flush_period: 1.0          # s, ours: at most ~1 s of data lost if the recorder is killed
      compression: none          # CPU is scarce (2 cores); bags are small
    # Off the tick's path: CPU 0, below the others (its 1000-deep queues absorb the lag).
    # Measured (docs/performance.md): without scheduling 0.73 % deadline misses in 60 s,
    # with nice only 0.04 %, with nice + CPUs 0.02 %. CPUs missing here: warned, not applied.
    scheduling: {nice: 10, cpus: [0]}
  # Live view for Foxglove (launch_trial --live [--live-port P]; headneck_monitor.live_view):
  # serves these topics (empty: the recorded ones) and /tf at ws://host:port. Off the tick's
  # path like the recorder: CPU 0, nice 10; it reads best effort and drops rather than queues.
  live:
    port: 8765                   # Foxglove's default WebSocket port
    host: 127.0.0.1              # this machine only
    topics: []
    scheduling: {nice: 10, cpus: [0]}
  nodes:                         # start order; the recorder (implicit) starts first
    mpc:
      module: headneck_mpc.mpc_node
      node_name: headneck_mpc
      package: headneck_mpc
      parameters:
        mode: rti                # real-time iteration (the real-time controller)
      # The tick path (plant -> MPC -> plant) on its own CPU. Fast DDS's asynchronous sender
      # (dds.asyn.*) sends the participant announcements every ~3 s, 3-4 ms of CPU each here
      # (27 closed localhost ports probed per announcement with LOCALHOST discovery); on
      # CPU 1 it delays the round trip past the deadline (perf sched): on CPU 0.
      # The preparation phase (thread mpc.prepare, ~0.85 ms a tick, after the answer) runs
      # on CPU 0 too: inline it kept CPU 1 ~85 % busy (perf sched), so that a slower host
      # minute saturated CPU 1 and the misses came in runs of 5-20 ticks.
      # SCHED_FIFO (realtime_scheduling): every thread (tick thread, Fast DDS receive
      # threads) 49, below the plant's 50 (its timer starts each tick); the preparation 40
      # (on CPU 0 it preempts the player and recorder, SCHED_OTHER, ~0.85 ms a tick); the
      # announcements (dds.asyn*) FIFO 10 on CPU 0: at SCHED_OTHER a busy loop on CPU 0 starved
      # them and the plant's and MPC's FIFO threads waited on them (priority inversion: 60 s
      # with the loop on CPU 0, plant stalls up to 38 ms, 118 deadline misses, head-pitch VAF
      # -108 %; at FIFO 10, 40 s: 0 misses, VAF 99.9 %).
      scheduling: {cpus: [1], fifo: 49, mlockall: true,
                   threads: {'dds.asyn*': {cpus: [0], fifo: 10},
                             'mpc.prepare': {cpus: [0], fifo: 40}}}
      modes:
        lockstep: {use_sim_time: true}   # the MPC is in lockstep when on sim time
    plant:
      module: headneck_plant.plant_node
      node_name: plant_node
      package: headneck_plant
      params_file: plant.yaml
      scheduling: {cpus: [1], fifo: 50, mlockall: true,   # with the MPC, as the MPC
                   threads: {'dds.asyn*': {cpus: [0], fifo: 10}}}
      parameters:
        end_time: ${duration}    # the plant exits 0 at the end of the trial
        # start (tick 0 / start gate) only once DDS has matched the MPC and the recorder on
        # the joint state and odom, and the start permit has come: the launcher's latched
        # /headneck/start_permit once the recorder has matched every recorded per-tick topic
        # and every node is idle (warm start); under trial.launch.py the recorder's ready
        wait_for_subscribers: '${subscribers:/headneck/joint_states}'
        wait_for_recorder: ${start_wait}
        recorder_ready_topic: ${start_topic}
      modes:
        realtime: {mode: realtime}
        lockstep: {mode: lockstep}
    player:
      module: perturbation_player.player_node
      node_name: perturbation_player
      package: perturbation_player
      params_file: player.yaml
      # On the tick path: the MPC answers x_k with the newest perturbation it holds, so a
      # late d_k means x_k is answered with d_{k-1} (counted: the MPC's perturbation_behind).
      # At nice 5 a busy loop on CPU 0 (nice 0) delayed the player by up to ~10 ms: no
      # deadline missed, but head-pitch VAF against the offline loop 96.8 % and 85.2 % in two
      # 60 s runs; SCHED_FIFO 20 (above Fast DDS's senders, below the MPC's preparation; the
      # player uses ~7 % of a CPU) and lead_ticks 4: 99.7 % and 99.9 % (interleaved A/B).
      scheduling: {cpus: [0], fifo: 20}
      parameters:
        profile: ${profile}
        source: ${source}
      modes:
        # realtime: start once plant, MPC and recorder listen (no sample lost at the start);
        # zero pre-roll until the plant's start gate opens (docs/interfaces.md "Tick protocol")
        # lead_ticks 4: d_k is sent four ticks (20 ms) before t_k, within the plant's
        # perturbation_lookahead of 10. A d_k that arrives after x_k makes the MPC answer x_k
        # with d_{k-1} (torque off the offline loop by 1e-2..4e-2 N m, decaying over seconds
        # with the slow lower-pitch mode); with one tick of lead that happened now and then
        # (head-pitch VAF 91 % in a 60 s run), four leave room for a late player
        realtime: {mode: realtime, wait_for_subscribers: '${subscribers:/trunk/accel}',
                   wait_for_plant: true, lead_ticks: 4}
        lockstep: {mode: lockstep, use_sim_time: true,
                   wait_for_subscribers: '${subscribers:/trunk/accel}'}
    sickness:
      # online motion sickness (SVC IN1 MSI, MSDV_z) of the plant's head and trunk IMUs:
      # remove this entry to run without it. Off the tick path: CPU 0, nice 10 (it steps
      # its models from a 2 Hz timer over the buffered samples)
      module: headneck_monitor.sickness_node
      node_name: sickness_node
      package: headneck_monitor
      scheduling: {nice: 10, cpus: [0]}
  wiring:                        # docs/interfaces.md topics that must match before the run
    - {topic: /trunk/accel, publisher: player, subscribers: [plant, mpc, recorder]}
    - {topic: /headneck/joint_states, publisher: plant, subscribers: [mpc, recorder]}
    - {topic: /trunk/odom, publisher: plant, subscribers: [mpc, recorder]}
    - {topic: /headneck/torque_cmd, publisher: mpc, subscribers: [plant, recorder]}
    - {topic: /headneck/head_pose, publisher: plant, subscribers: [recorder]}
    - {topic: /headneck/head_twist, publisher: plant, subscribers: [recorder]}
    - {topic: /headneck/tick_status, publisher: plant, subscribers: [recorder]}
    - {topic: /headneck/head_imu, publisher: plant, subscribers: [sickness]}
    - {topic: /trunk/imu, publisher: plant, subscribers: [sickness]}
    - {topic: /clock, publisher: plant, subscribers: [player, mpc, recorder], modes: [lockstep]}
