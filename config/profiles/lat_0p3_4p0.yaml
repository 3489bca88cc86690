# Lateral (y, left) trunk multisine, 0.3-4.0 Hz: same design as ap_0p3_4p0 on the y axis
# (our choice, no source: the paper only fitted anterior-posterior data). Units: s, Hz, m/s^2.
name: lat_0p3_4p0
description: Lateral multisine 0.3-4.0 Hz, flat acceleration spectrum, 0.5 m/s^2 RMS
components:
  - type: multisine
    channel: ay              # trunk linear acceleration y (left), m/s^2
    f_min: 0.3               # Hz, as the AP profiles
    f_max: 4.0               # Hz, as ap_0p3_4p0
    period: 20.0             # s, ours: 0.05 Hz line spacing (75 lines)
    n_periods: 4             # ours: periods for FRF averaging
    fade: 2.0                # s, ours: raised-cosine fade of the displacement
    spectrum: flat_acceleration  # ours
    rms: 0.5                 # m/s^2, ours, as the AP profiles
    rms_of: acceleration
