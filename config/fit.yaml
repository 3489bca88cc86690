# MPC weight fit (headneck_analysis.fitting; `fit --trials ... --out weights.yaml`).
# The fitted weights are five of the paper's six (docs/references.md, "Fitted weights"): scaling
# all weights together leaves the MPC unchanged, so q_upper_pitch stays at the paper's 9.5e4 (ours;
# headneck_analysis.fitting docstring) and the others are fitted relative to it. The search box is
# log10(start) +- span_decades (ours). Budgets are ours: the full four-bandwidth fit on the
# linearized fast path stays well inside 10 minutes on 2 cores.
fit:
  parameters: [q_lower_pitch, qd_lower_pitch, qd_upper_pitch, tau_lower_pitch,
               tau_upper_pitch]
  span_decades: 1.5
  popsize: 12          # scipy differential_evolution: 12 x 5 = 60 individuals
  maxiter: 80          # generations
  seed: 1
  tol: 1.0e-6
  minimax_maxiter: 30  # SLSQP iterations of the epigraph minimax
  fd_step: 1.0e-3      # log10 units
  skip_periods: 1      # leading multisine period dropped as transient
  workers: 2
  confirm: true
  controller: rti      # nonlinear confirmation with headneck_mpc RtiController
  torque_reference: gravity   # as mpc.yaml torque_reference (the linear path must match)
  ga_objective: angles # GA stage objective: angles = RMSE of head pitch (the paper, section
                       #   2.3); signals = mean normalised RMSE of the four head signals (ours)
  timing: false        # true: fit activation (10-40 ms) and total delay (15-35 ms) as well
