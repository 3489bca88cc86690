# headneck fit --published --timing result
# made by: fit --published B8EC --timing --vestibular-delays 5 \
#     --out config/mpc_b8ec_vestibular_fit.yaml (docs/science.md, "Neuromuscular timing")
# fitted to the published readings happee2017_b8ec_pitch, happee2017_b8ec_x_global,
#     happee2017_b8ec_x_rh with neuromuscular timing (linearized loop, efference copy, bounds
#     inactive)
# timing: sensory delay 15 ms, motor delay 10 ms (fixed: only the totals with it are identified),
#     activation 40.0 ms, trunk motion (vestibular) delay 5 ms
# cost 0.2784 (start weights without timing: 0.5598); best cost per total delay (ms): {"15":
#     0.3224356732160043, "20": 0.3437692585467166, "20, vestibular 15": 0.28953255731485816,
#     "25": 0.3951167614295982, "25, vestibular 15": 0.27835100541215646, "30":
#     0.48551387777161525, "30, vestibular 15": 0.28670151035794317, "35": 0.5984965960216774,
#     "35, vestibular 15": 0.3305530369113461}
# at the search bounds (not identified): qd_upper_pitch, terminal_q_lower_pitch,
#     terminal_q_upper_pitch, terminal_qd_lower_pitch, terminal_qd_upper_pitch, activation
# 1585 evaluations, 17.5 s
# | condition | signal | f, Hz | gain model/published | phase model - published, deg |
# |---|---|---|---|---|
# | B8EC | pitch | 0.306 (low-power line) | 0.835 | -43 |
# | B8EC | pitch | 0.778 | 1.17 | -8 |
# | B8EC | pitch | 1.11 | 0.96 | -18 |
# | B8EC | pitch | 2.48 | 0.916 | +4 |
# | B8EC | pitch | 5.52 | 1.15 | -5 |
# | B8EC | pitch | 7.95 | 1.04 | +14 |
# | B8EC | x_rh | 0.306 (low-power line) | 0.842 | -38 |
# | B8EC | x_rh | 0.778 | 1.14 | -11 |
# | B8EC | x_rh | 1.11 | 0.944 | -20 |
# | B8EC | x_rh | 2.48 | 0.77 | +1 |
# | B8EC | x_rh | 5.52 | 1.1 | +2 |
# | B8EC | x_rh | 7.95 | 1.05 | -3 |
mpc:
  w_q: [127634.08478737812, 127634.08478737812, 127634.08478737812, 95000.0, 95000.0,
    95000.0]
  w_qd: [319.8547247894913, 319.8547247894913, 319.8547247894913, 0.00046000002617907547,
    0.00046000002617907547, 0.00046000002617907547]
  w_tau: [215.97162513092957, 215.97162513092957, 215.97162513092957, 92.83364841161517,
    92.83364841161517, 92.83364841161517]
  wn_q: [6979.183165705804, 6979.183165705804, 6979.183165705804, 0.009712000126547797,
    0.009712000126547797, 0.009712000126547797]
  wn_qd: [1328.7673898880048, 1328.7673898880048, 1328.7673898880048, 0.0004600090087681041,
    0.0004600090087681041, 0.0004600090087681041]
timing:
  sensory_delay: 0.015
  motor_delay: 0.01
  activation: 0.04
  deactivation: 0.0
  vestibular_delay: 0.005
