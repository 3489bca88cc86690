# Vertical (z, up) trunk multisine, 0.3-4.0 Hz: same design as ap_0p3_4p0 on the z axis
# (our choice, no source). Gravity is NOT part of d: the plant adds it. Units: s, Hz, m/s^2.
name: vert_0p3_4p0
description: Vertical multisine 0.3-4.0 Hz, flat acceleration spectrum, 0.5 m/s^2 RMS
components:
  - type: multisine
    channel: az              # trunk linear acceleration z (up), m/s^2, gravity excluded
    f_min: 0.3               # Hz, as the AP profiles
    f_max: 4.0               # Hz
    period: 20.0             # s, ours: 0.05 Hz line spacing (75 lines)
    n_periods: 4             # ours
    fade: 2.0                # s, ours
    spectrum: flat_acceleration  # ours
    rms: 0.5                 # m/s^2, ours
    rms_of: acceleration
