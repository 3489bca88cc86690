# Single lane change to the left (our choice): 3.5 m lateral shift (a motorway lane width,
# ours) in 4 s, one sine period of lateral acceleration, peak 2 pi W / T^2 = 1.37 m/s^2; the
# trunk ends at rest laterally. Units: s, m, m/s^2.
name: lane_change
description: Lane change 3.5 m left in 4 s (peak lateral acceleration 1.37 m/s^2)
duration: 7.0                # s: 1 s before, 4 s manoeuvre, 2 s after (ours)
components:
  - type: lane_change
    channel: ay              # m/s^2, + = left (REP-103)
    width: 3.5               # m, ours
    duration: 4.0            # s, ours
    start: 1.0               # s, ours
