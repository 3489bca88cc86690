# Example population x scenario grid for `sweep` (headneck_analysis.sweep). Every combination of
# bodies x profiles x amplitude_scales x weight_sets is one case: an offline closed-loop run of
# the plant and the RTI MPC (headneck_analysis.simulator). Units: s, m/s^2 (through the profiles).
# Relative file names are relative to this file; body names not found here are taken from the
# installed headneck_plant config, profile names from perturbation_player's profiles.
sweep:
  bodies:                        # label: body YAML
    p05_female: body_p05_female.yaml   # ANSUR II 5th percentile woman (de Leva female table)
    p50_male: body_p50_male.yaml       # ANSUR II 50th percentile man
    p95_male: body_p95_male.yaml       # ANSUR II 95th percentile man
  profiles:                      # perturbation_player profile names (or YAML files)
    - ap_0p3_1p2                 # the paper's four AP multisine bandwidths (Forbes 2013)
    - ap_0p3_2p0
    - ap_0p3_4p0
    - ap_0p3_8p0
  amplitude_scales: [0.5, 1.0]   # ours: the profiles' 0.5 m/s^2 RMS and half of it
  # label: null (the MPC settings' weights and timing) | weights YAML (its timing: section,
  # none = without timing) | mpc weight fields (without timing)
  weight_sets:
    fitted: null                 # mpc.yaml's: fitted with its timing to the published FRFs
    paper: {}                    # the paper's weights (weight fields left out keep the paper's)
  duration: 42.0                 # s, ours: fade (2 s) + two 20 s periods of each multisine
  seed: 0                        # case seeds (used with random_phases)
  random_phases: false           # true: multisine phases drawn from each case's seed
  # mpc_config: my_mpc.yaml      # optional MPC settings (default: the installed mpc.yaml)
  # body_scaling: none           # optional: weight sets as given for every body (default: the
  #                              #   MPC settings' body_scaling, similar: scaled from their
  #                              #   reference_body to each body, headneck_mpc.body_scaling)
  # pair_weights: true           # optional: each body runs only the weight set of its own label,
  #                              #   as given (the body's own weights); weight_sets then needs
  #                              #   one entry per body label
  # references:                  # optional: profile -> trial CSV, for the VAF columns
  #   ap_0p3_2p0: trial_ap_0p3_2p0.csv
