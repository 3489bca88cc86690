# Slalom (numbers from the task brief): lateral acceleration sinusoid at 0.2 Hz with 4 m/s^2
# amplitude (a brisk slalom), 4 whole cycles at full amplitude between half cycles at half
# amplitude (our choice), so the lateral velocity oscillates about 0 (+-3.2 m/s) and ends at 0
# (no drift; the trunk ends pi A / w^2 = 8.0 m to the left). Units: s, Hz, m/s^2.
name: slalom
description: Slalom 0.2 Hz, 4 m/s^2 lateral acceleration amplitude, 4 cycles
duration: 28.0               # s: 1 s before, 25 s slalom, 2 s after (ours)
components:
  - type: slalom
    channel: ay              # m/s^2, + = left
    frequency: 0.2           # Hz (brief)
    peak_accel: 4.0          # m/s^2 (brief)
    n_cycles: 4              # ours
    start: 1.0               # s, ours
