# headneck fit --published --timing result
# fitted to the published readings happee2017_b8ec_pitch, happee2017_b8ec_x_global,
#     happee2017_b8ec_x_rh with neuromuscular timing (linearized loop, efference copy, bounds
#     inactive)
# timing: sensory delay 5 ms, motor delay 10 ms (fixed: only the total is identified), activation
#     40.0 ms
# cost 0.3224 (start weights without timing: 0.5598); best cost per total delay (ms): {"15":
#     0.3224356732160043, "20": 0.3437692585467166, "25": 0.3951167614295982, "30":
#     0.48551387777161525, "35": 0.5984965960216774}
# at the search bounds (not identified): qd_upper_pitch, terminal_q_upper_pitch,
#     terminal_qd_lower_pitch, terminal_qd_upper_pitch, activation
# 857 evaluations, 50.4 s
# | condition | signal | f, Hz | gain model/published | phase model - published, deg |
# |---|---|---|---|---|
# | B8EC | pitch | 0.306 (low-power line) | 0.871 | -46 |
# | B8EC | pitch | 0.778 | 1.18 | -5 |
# | B8EC | pitch | 1.11 | 1.01 | -13 |
# | B8EC | pitch | 2.48 | 0.99 | +8 |
# | B8EC | pitch | 5.52 | 1.11 | +9 |
# | B8EC | pitch | 7.95 | 1.07 | +40 |
# | B8EC | x_rh | 0.306 (low-power line) | 0.819 | -41 |
# | B8EC | x_rh | 0.778 | 1.07 | -9 |
# | B8EC | x_rh | 1.11 | 0.924 | -16 |
# | B8EC | x_rh | 2.48 | 0.793 | +2 |
# | B8EC | x_rh | 5.52 | 1.14 | +0 |
# | B8EC | x_rh | 7.95 | 1.04 | -7 |
mpc:
  w_q: [167482.83825819482, 167482.83825819482, 167482.83825819482, 95000.0, 95000.0,
    95000.0]
  w_qd: [663.8396029292882, 663.8396029292882, 663.8396029292882, 0.00046040143860733875,
    0.00046040143860733875, 0.00046040143860733875]
  w_tau: [287.1628725265577, 287.1628725265577, 287.1628725265577, 0.2013758277908269,
    0.2013758277908269, 0.2013758277908269]
  wn_q: [111.62115819520653, 111.62115819520653, 111.62115819520653, 0.009806219093861448,
    0.009806219093861448, 0.009806219093861448]
  wn_qd: [0.0013301277802825462, 0.0013301277802825462, 0.0013301277802825462, 0.00046116453996703204,
    0.00046116453996703204, 0.00046116453996703204]
timing:
  sensory_delay: 0.005
  motor_delay: 0.01
  activation: 0.04
  deactivation: 0.0
