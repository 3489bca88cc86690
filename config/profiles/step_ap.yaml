# Anterior-posterior acceleration steps (our choice): +0.5 m/s^2 for 1 s, then -0.5 m/s^2 for
# 1 s, so the trunk moves 0.5 m forward and ends at rest (v = 0.5 m/s at the switch).
# Units: s, m/s^2. Ideal steps (infinite jerk): for step-response tests, not realism.
name: step_ap
description: AP acceleration step +0.5 then -0.5 m/s^2, 1 s each (0.5 m move, ends at rest)
duration: 5.0                # s: 1 s rest, 2 s move, 2 s settling (ours)
components:
  - type: step
    channel: ax              # m/s^2, forward
    amplitude: 0.5           # m/s^2, ours
    start: 1.0               # s, ours: 1 s of rest first
    hold: 1.0                # s, ours
  - type: step
    channel: ax
    amplitude: -0.5          # m/s^2: brakes the trunk back to rest
    start: 2.0               # s
    hold: 1.0                # s
