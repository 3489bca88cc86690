# MPC weights with the roll weights fitted to the lateral condition LatEC (Happee et al. 2023,
# lateral seat perturbation, eyes closed, 0.12-4 Hz head roll;
# config/published_frf/happee2023_latec_roll.csv; frame and lateral sign not verified, see
# docs/references.md), without timing: pitch and yaw weights are those fitted to B8EC without
# timing (config/mpc_b8ec_untimed_fit.yaml). Written by
#   fit --published LatEC --out config/mpc_latec_fit.yaml
# (headneck_analysis.fit_lateral, default body). Use as launch_trial --mpc-config <this file>
# (MPC and plant without timing) or simulate/report --weights <this file>.
# headneck fit --published (head roll) result
# fitted to the published head-roll readings happee2023_latec_roll (linearized loop, bounds
#     inactive; roll weights only, pitch and yaw as the start)
# cost 0.2378 (per start: {"start": 0.24879123904211856, "global": 0.23784152009569526}), 5642
#     evaluations, 16.3 s
# weights at the search bounds (not identified): none
# | condition | signal | f, Hz | gain model/published | phase model - published, deg |
# |---|---|---|---|---|
# | LatEC | roll | 0.121 | 1.2 | +47 |
# | LatEC | roll | 0.199 | 0.958 | +30 |
# | LatEC | roll | 0.321 | 0.885 | +12 |
# | LatEC | roll | 0.559 | 1.01 | -17 |
# | LatEC | roll | 0.872 | 1.02 | -22 |
# | LatEC | roll | 1.4 | 0.861 | -2 |
# | LatEC | roll | 2.09 | 1.19 | +11 |
# | LatEC | roll | 3.99 | 0.891 | +23 |
mpc:
  w_q: [364100.0, 373872.19862944615, 364100.0, 95000.0, 95000.0, 95000.0]
  w_qd: [922.4, 34828.332812322966, 922.4, 0.46, 53.746931148804194, 0.46]
  w_tau: [946.5, 1269.282654417737, 946.5, 12.63, 1400.875174128283, 12.63]
  wn_q: [7.0, 0.030800668300442598, 7.0, 9.712, 13.085782419038201, 9.712]
  wn_qd: [1.329, 0.0021189260617942513, 1.329, 0.46, 718.1887874144555, 0.46]
