# Anterior-posterior (x, forward) trunk multisine, 0.3-4.0 Hz: one of the paper's four
# bandwidths (Forbes et al. 2013, see docs/references.md "The experiment the paper fitted to").
# Line spacing, amplitude and duration of that experiment are not public: every number below
# is our documented choice. Units: s, Hz, m/s^2. d is trunk acceleration, world frame, no gravity.
name: ap_0p3_4p0
description: AP multisine 0.3-4.0 Hz, flat acceleration spectrum, 0.5 m/s^2 RMS, 20 s period
components:
  - type: multisine
    channel: ax              # trunk linear acceleration x (forward), m/s^2
    f_min: 0.3               # Hz, lower band edge (paper / Forbes 2013)
    f_max: 4.0               # Hz, upper band edge (paper / Forbes 2013)
    period: 20.0             # s, ours: 0.05 Hz line spacing, 0.3 Hz is the 6th harmonic; 75 lines
    n_periods: 4             # ours: 4 intact periods to average FRFs over (n_periods:=1: short trial)
    fade: 2.0                # s, ours: raised-cosine fade of the displacement at each end
    line_step: 1             # every harmonic in the band is excited
    spectrum: flat_acceleration  # ours: equal acceleration per line (seat-rig style input)
    rms: 0.5                 # m/s^2, ours: steady RMS of the acceleration (mid comfort range;
    rms_of: acceleration     #   peak displacement 0.07-0.14 m over the four bands)
    phases: schroeder        # Schroeder phases + crest-factor reduction (crest factor ~1.5-1.6)
    crest_iterations: 100    # ours: clip-and-restore iterations
