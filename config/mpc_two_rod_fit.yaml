# MPC weights for the two-rod body of the paper's text (config/body_two_rod.yaml), an
# alternative to the default body and weights: written by
#   fit --published happee2017_b8ec --body config/body_two_rod.yaml --out
#       config/mpc_two_rod_fit.yaml
# (headneck_analysis.fit_published; the paper's weights and the default body's do not stabilise
# this body). Use together with the body: launch_trial --mpc-config <this file> (body_file below)
# and the plant's body_file: body_two_rod.yaml; report --body config/body_two_rod.yaml:<this file>.
# Every other setting is config/mpc.yaml's. reference_body names the body the weights were fitted
# for, so they run as given with it and are scaled (mpc.body_scaling) for any other body.
# headneck fit --published result
# fitted to the published readings happee2017_b8ec_pitch, happee2017_b8ec_x_rh (linearized loop,
#     bounds inactive; head pitch and X_RH)
# body: config/body_two_rod.yaml; MPC settings: mpc.yaml (dt 0.005, horizon 25, torque reference
#     gravity)
# cost 1.196 (per start: {"paper": 1200.0, "start": 1200.0, "global": 1.1957134407257226}), 6619
#     evaluations, 26.1 s
# weights at the search bounds (not identified): q_lower_pitch, qd_upper_pitch,
#     terminal_qd_upper_pitch
# gain model/published per point (signal f Hz: ratio, phase model-published deg):
#   pitch 0.306: 1.01, -43
#   pitch 0.778: 1.39, -16
#   pitch 1.11: 1.05, -27
#   pitch 2.48: 0.79, -2
#   pitch 5.52: 0.642, +17
#   pitch 7.95: 0.538, +65
#   x_rh 0.306: 0.744, -38
#   x_rh 0.778: 1, -20
#   x_rh 1.11: 0.772, -30
#   x_rh 2.48: 0.558, -11
#   x_rh 5.52: 0.711, -10
#   x_rh 7.95: 0.624, -16
mpc:
  body_file: body_two_rod.yaml
  reference_body: body_two_rod.yaml   # the weights below are this body's own (not scaled)
  w_q: [73999999.82591908, 73999999.82591908, 73999999.82591908, 95000.0, 95000.0,
    95000.0]
  w_qd: [100243.52476161472, 100243.52476161472, 100243.52476161472, 0.45999999999999985,
    0.45999999999999985, 0.45999999999999985]
  w_tau: [683.7418063464092, 683.7418063464092, 683.7418063464092, 0.012033996864409249,
    0.012033996864409249, 0.012033996864409249]
  wn_q: [64.23839581787483, 64.23839581787483, 64.23839581787483, 10.144558109863663,
    10.144558109863663, 10.144558109863663]
  wn_qd: [1.055849378441237, 1.055849378441237, 1.055849378441237, 0.4600018092948501,
    0.4600018092948501, 0.4600018092948501]
