# MPC weights fitted to the low-bandwidth condition B1EC (Happee et al. 2017, 0.3-1.2 Hz, eyes
# closed; config/published_frf/happee2017_b1ec_pitch.csv) for the model without neuromuscular
# timing, the counterpart of config/mpc_b8ec_untimed_fit.yaml (fitted to B8EC, 0.3-8 Hz):
# written by
#   fit --published B1EC --out config/mpc_b1ec_fit.yaml
# (headneck_analysis.fit_published, default body). Use as launch_trial --mpc-config <this file>
# or report --weights <this file>; every other setting is config/mpc.yaml's (no timing). What
# changes between the two conditions: python -m headneck_analysis.modulation
# --fit B8EC=mpc_b8ec_untimed_fit.yaml --fit B1EC=mpc_b1ec_fit.yaml --out DIR
# (docs/science.md, "Modulation with bandwidth").
# headneck fit --published result
# fitted to the published readings happee2017_b1ec_pitch (linearized loop, bounds inactive; head
#     pitch and X_RH)
# body: body_50th_male.yaml; MPC settings: mpc.yaml (dt 0.005, horizon 25, torque reference
#     gravity)
# cost 0.004121 (per start: {"paper": 10.639648214710741, "start": 0.0680245927959101, "global":
#     0.004121219114095646}), 7957 evaluations, 14.0 s
# weights at the search bounds (not identified): qd_lower_pitch, qd_upper_pitch,
#     terminal_q_lower_pitch
# gain model/published per point (condition signal f Hz: ratio, phase model-published deg):
#   B1EC pitch 0.324: 0.943, -2
#   B1EC pitch 0.442: 1.01, -1
#   B1EC pitch 0.603: 1.05, +1
#   B1EC pitch 0.824: 1.03, +1
#   B1EC pitch 1.12: 0.969, +0
mpc:
  w_q: [0.7487815528648273, 0.7487815528648273, 0.7487815528648273, 95000.0, 95000.0,
    95000.0]
  w_qd: [1.0020808835857313, 1.0020808835857313, 1.0020808835857313, 0.4605760808409865,
    0.4605760808409865, 0.4605760808409865]
  w_tau: [10990.043919709782, 10990.043919709782, 10990.043919709782, 306.16434568558674,
    306.16434568558674, 306.16434568558674]
  wn_q: [73999999.99999985, 73999999.99999985, 73999999.99999985, 2475452.041412687,
    2475452.041412687, 2475452.041412687]
  wn_qd: [327867.41609683546, 327867.41609683546, 327867.41609683546, 43895898.96294562,
    43895898.96294562, 43895898.96294562]
