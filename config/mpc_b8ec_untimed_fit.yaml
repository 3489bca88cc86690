# MPC weights fitted to the B8EC readings (Happee et al. 2017, 0.3-8 Hz, eyes closed;
# config/published_frf/happee2017_b8ec_*.csv) for the model WITHOUT neuromuscular timing (no
# sensory or motor delay, no activation): the delay-free counterpart of config/mpc.yaml, and the
# weights of headneck_mpc.settings.UNTIMED_WEIGHTS (the default of the linear and converged
# controllers and of the fits without --timing). Written by
#   fit --published happee2017_b8ec --out config/mpc_b8ec_untimed_fit.yaml
# (headneck_analysis.fit_published, default body): linearized least squares of log gain and
# phase of head pitch and X_RH, five stage and four terminal weights free, q_upper_pitch held
# at the paper's 9.5e4 (a common scale leaves the MPC unchanged); roll/yaw = pitch of the same
# joint (ours); rounded to 4 digits. w_qd and wn_qd of the upper joint sit on the search
# bounds and the upper torque and terminal weights are not identified (docs/science.md).
# Its phase leads the readings by up to 40 deg at 8 Hz: the loop has no lag. Use as
# launch_trial --mpc-config <this file>, report --weights <this file>, or
# modulation --fit B8EC=mpc_b8ec_untimed_fit.yaml (docs/science.md, "Modulation with
# bandwidth"); every other setting is config/mpc.yaml's.
mpc:
  w_q: [3.641e+5, 3.641e+5, 3.641e+5, 9.5e+4, 9.5e+4, 9.5e+4]     # 1/rad^2
  w_qd: [922.4, 922.4, 922.4, 0.46, 0.46, 0.46]                   # s^2/rad^2
  w_tau: [946.5, 946.5, 946.5, 12.63, 12.63, 12.63]               # 1/(N m)^2
  wn_q: [7.0, 7.0, 7.0, 9.712, 9.712, 9.712]
  wn_qd: [1.329, 1.329, 1.329, 0.46, 0.46, 0.46]
