# Head-neck NMPC settings (headneck_mpc.ocp.MpcSettings; load with load_mpc_settings).
# Vectors of 6 are in JOINT_NAMES order:
#   [lower_pitch, lower_roll, lower_yaw, upper_pitch, upper_roll, upper_yaw]
# Units SI (rad, rad/s, N m, s). Sources: the paper (Messiou, Papaioannou & Happee; section 2.2;
# its fitted weights of section 3 are config/mpc_paper.yaml), see docs/references.md "The
# reference paper"; "ours" = our choice (docs/references.md "Our choices").
# Infinite bounds are written .inf / -.inf.
mpc:
  body_file: body_50th_male.yaml   # the MPC's own body model (may differ from the plant's)
  dt: 0.005                        # s, paper control step
  horizon: 25                      # intervals, paper: 25 samples = 0.125 s
  substeps: 1                      # RK4 steps per interval (ours: fastest mode 13.5 1/s)
  # Stage LSQ weights, fitted together with the neuromuscular timing below to the published
  # FRF readings config/published_frf/happee2017_b8ec_*.csv (Happee et al. 2017 J Biomech 58,
  # Fig. 5, 0.3-8 Hz eyes closed, a third-party digitisation; see docs/references.md and
  # docs/science.md, "Neuromuscular timing"): linearized least squares of log gain and phase
  # of head pitch and X_RH, default body, five stage and four terminal weights free,
  # q_upper_pitch held at the paper's 9.5e4 (a common scale leaves the MPC unchanged);
  # roll/yaw = pitch of the same joint (ours); rounded to 4 digits. Made by
  #   fit --published B8EC --timing --vestibular-delays 5 --out FILE
  # (cost 0.278; with one sensory delay for joint and trunk at best 0.322). w_qd of the upper
  # joint and all four terminal weights sit on the search bounds: not identified
  # (docs/science.md). With the paper's own weights (config/mpc_paper.yaml) the head responds
  # 50-120x less than people do.
  w_q: [1.276e+5, 1.276e+5, 1.276e+5, 9.5e+4, 9.5e+4, 9.5e+4]     # 1/rad^2
  w_qd: [319.9, 319.9, 319.9, 4.6e-4, 4.6e-4, 4.6e-4]             # s^2/rad^2
  w_tau: [216.0, 216.0, 216.0, 92.83, 92.83, 92.83]               # 1/(N m)^2
  w_head_pitch_world: 0.0          # 1/rad^2, optional head-in-space output, off (ours)
  # LSQ torque reference (ours): gravity = the static torque holding q = 0 against gravity in the
  # current trunk orientation (trunk not accelerating), computed in the preparation. The head CoM
  # is anterior of both joints (Mortensen 2014: 16.4 mm), so upright needs ~-0.62 N m of pitch
  # torque; with the paper's literal r = 0 (zero) the head sags slowly (poles near -0.1 1/s,
  # 0.02-0.03 rad in a 0.5 m/s^2 trial, against ~3e-3 rad of response with the paper's weights).
  # The paper's Fig. 1 geometry is unpublished, so its r = 0 may have meant a CoM above the
  # joints.
  torque_reference: gravity
  # Terminal LSQ weights (the paper publishes none; fitted with the stage weights above)
  wn_q: [6979.0, 6979.0, 6979.0, 9.712e-3, 9.712e-3, 9.712e-3]
  wn_qd: [1329.0, 1329.0, 1329.0, 4.6e-4, 4.6e-4, 4.6e-4]
  wn_head_pitch_world: 0.0
  # State bounds on x_1..x_N (paper bounds the pitch angles and rates by the experimental
  # ranges, not published; ours: +-0.5 rad, +-5 rad/s, far beyond the responses, inside the
  # plant's run-stopping limits; roll and yaw free)
  q_min: [-0.5, -.inf, -.inf, -0.5, -.inf, -.inf]
  q_max: [0.5, .inf, .inf, 0.5, .inf, .inf]
  qd_min: [-5.0, -.inf, -.inf, -5.0, -.inf, -.inf]
  qd_max: [5.0, .inf, .inf, 5.0, .inf, .inf]
  tau_min: [-20.0, -20.0, -20.0, -20.0, -20.0, -20.0]   # N m, paper
  tau_max: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0]         # N m, paper
  # The paper's Eq. 1 (optional): pitch_bounds: data bounds the pitch angle and rate of both
  # joints by the experiment's min and max head pitch rel. trunk (rad) and pitch rate (rad/s),
  # data_pitch and data_pitch_rate, as `fit --bounds-from-data` writes them (its output YAML
  # carries all three keys); config (default) uses q_min/q_max, qd_min/qd_max above.
  pitch_bounds: config
  data_pitch: [-.inf, .inf]
  data_pitch_rate: [-.inf, .inf]
  # Solver (ours)
  qp_backend: riccati              # riccati: bound-free QP solved in the preparation, HPIPM only
                                   #   when a bound would bind; hpipm: always the full QP
  qp_iter_max: 30                  # HPIPM iterations per QP
  qp_tol: 1.0e-6                   # HPIPM residual tolerances (stat, eq, ineq, comp), absolute
  qp_mu0: 1.0e+4                   # HPIPM initial barrier (weights' cost scale: 3 iterations)
  feedback_budget_ms: 4.0          # feedback longer than this -> fallback (of a 5 ms tick)
  relax_ticks: 25                  # ticks without state bounds after a failed QP
  prepare_openmp: false            # stage sensitivities in an OpenMP loop: 1.2 -> 0.7 ms
                                   #   in-process, but starves the stack on 2 cores (ours)
  converged_tol: 1.0e-9            # converged (SQP) mode: step inf-norm tolerance
  converged_iter_max: 50
  # Bodies (ours; docs/science.md, "Bodies"): the weights and torque bounds above are set for
  # reference_body. With body_scaling: similar (default) an MPC predicting with another body
  # scales them (headneck_mpc.body_scaling: rate weights with the body's time scale, torque
  # weights and bounds with its gravitational torque per rad, and a two-factor correction for
  # the horizon fixed in seconds) so its closed loop keeps the reference's damping and natural
  # frequency relative to the body's pendulum frequency; none: as given. The reference body
  # itself always runs the values above unchanged.
  body_scaling: similar
  reference_body: body_50th_male.yaml
# Neuromuscular timing (s; headneck_plant.neuromuscular, docs/science.md "Neuromuscular
# timing", sources in docs/references.md), fitted with the weights above within the literature's
# ranges: the MPC acts on the joint state sensed sensory_delay ago and on the trunk's motion
# sensed vestibular_delay ago, and predicts over the delays with its own past commands (an
# efference copy); a command reaches the muscles after motor_delay and builds torque with the
# first-order activation time constant (deactivation 0: the same). launch_trial gives this file
# to the plant too (timing_file), so the plant's muscles are the MPC's. Without this section
# the file is the model without timing (config/mpc_b8ec_untimed_fit.yaml has its weights).
timing:
  sensory_delay: 0.015             # joint state (neck proprioception), fitted in 5-35 ms totals
  motor_delay: 0.010               # fixed: only the total delay with the sensory one is identified
  activation: 0.040                # on the search bound (10-40 ms)
  deactivation: 0.0                # 0 = activation
  vestibular_delay: 0.005          # trunk state and acceleration (vestibular), fitted
