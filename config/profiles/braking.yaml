# Braking manoeuvre (our choice): service braking at -3 m/s^2 (firm but comfortable; ours),
# jerk-limited onset 0.75 s (4 m/s^3), held 3 s, released in 0.3 s as the vehicle stops.
# Speed lost: 3 * (0.75/2 + 3 + 0.3/2) = 10.6 m/s (about 38 km/h). Units: s, m/s^2.
name: braking
description: Braking at -3 m/s^2 (0.75 s onset, 3 s hold, 0.3 s release)
duration: 8.0                # s: 1 s before, 4.05 s braking, ~3 s after to settle (ours)
components:
  - type: pulse
    channel: ax              # m/s^2, forward; negative = decelerating
    amplitude: -3.0          # m/s^2, ours
    start: 1.0               # s, ours
    rise: 0.75               # s, ours
    hold: 3.0                # s, ours
    fall: 0.3                # s, ours: the stopping jerk
