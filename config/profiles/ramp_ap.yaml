# Anterior-posterior acceleration ramp (our choice): a jerk-limited vehicle acceleration,
# 0 -> 1.0 m/s^2 in 2 s (jerk 0.5 m/s^3, a comfortable-driving level, ours), held 2 s, then
# released at the end of the ramp component (step back to 0). The trunk keeps the gained
# velocity (3 m/s): intended, a vehicle speeding up. Units: s, m/s^2.
name: ramp_ap
description: AP acceleration ramp 0 -> 1 m/s^2 in 2 s, held 2 s
duration: 7.0                # s: 1 s rest, 4 s ramp + hold, 2 s after (ours)
components:
  - type: ramp
    channel: ax              # m/s^2, forward
    amplitude: 1.0           # m/s^2, ours
    start: 1.0               # s, ours
    rise: 2.0                # s, ours (jerk 0.5 m/s^3)
    hold: 2.0                # s, ours
