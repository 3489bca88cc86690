# The paper's MPC weights (Messiou, Papaioannou & Happee, section 3: the fitted pitch weights;
# docs/references.md "Fitted weights"): an alternative to the default weights of
# config/mpc.yaml, which are fitted to published FRFs because with these the head responds
# 50-120x less than people do (docs/science.md "Default weights and the magnitude people show").
# Roll/yaw = pitch of the same joint and terminal = stage weights are ours (the paper gives
# neither). Every other setting is config/mpc.yaml's. Use: launch_trial --mpc-config <this file>,
# simulate/fit --mpc-config, or a stack's mpc params_file.
mpc:
  w_q: [7.4e+3, 7.4e+3, 7.4e+3, 9.5e+4, 9.5e+4, 9.5e+4]       # 1/rad^2
  w_qd: [1.0e+4, 1.0e+4, 1.0e+4, 4.6e+3, 4.6e+3, 4.6e+3]      # s^2/rad^2
  w_tau: [3.0e+2, 3.0e+2, 3.0e+2, 9.8e+1, 9.8e+1, 9.8e+1]     # 1/(N m)^2
  wn_q: [7.4e+3, 7.4e+3, 7.4e+3, 9.5e+4, 9.5e+4, 9.5e+4]
  wn_qd: [1.0e+4, 1.0e+4, 1.0e+4, 4.6e+3, 4.6e+3, 4.6e+3]
