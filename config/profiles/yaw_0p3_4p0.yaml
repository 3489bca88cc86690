# Trunk yaw rotation multisine, 0.3-4.0 Hz. Our choice (no source): small seat-restrained trunk
# rotations, 0.5 deg RMS angle (peak about 1.8 deg), flat angular-velocity spectrum.
# Units: s, Hz, rad, rad/s^2. d column alpha_z is the world-frame angular acceleration.
name: yaw_0p3_4p0
description: Trunk yaw (about z, up; + = turn left) multisine 0.3-4.0 Hz, 0.5 deg RMS
components:
  - type: multisine
    channel: alpha_z         # trunk angular acceleration about world z, rad/s^2
    f_min: 0.3               # Hz, as the AP profiles
    f_max: 4.0               # Hz
    period: 20.0             # s, ours: 0.05 Hz line spacing (75 lines)
    n_periods: 4             # ours
    fade: 2.0                # s, ours
    spectrum: flat_velocity  # ours: equal angular velocity per line
    rms: 0.00873             # rad, ours: 0.5 deg RMS of the angle (acceleration RMS ~0.87 rad/s^2)
    rms_of: displacement
