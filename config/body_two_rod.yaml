# Head-neck body of a 50th percentile male following the paper's text (section 2.1): "the head
# ... a rigid body with a spheroid solid surface and the neck as two rigid bodies with
# cylindrical solid rods", gimbal 1 between the base and link 1, gimbal 2 between links 1 and 2.
# Alternative to body_50th_male.yaml (joint 2 at C0/C1, massless upper rod, one neck rod).
# SI units; frames and joint order: src/headneck_common/headneck_common/conventions.py.
# Sources (full references below and in config/body_50th_male.yaml):
#   [M14] Mortensen et al. 2014 OpenSim neck model (mjhmilla/kinematicPassengerModel,
#         models/Mortensen2014_rigidTorso.osim, commit 5df844cb): vertebra masses (cerv1..cerv7)
#         and joint frames (jointset offsets spine/cerv7 ... cerv5/cerv4)
#   [B80] Beier et al. 1979/80, 21 cadaver heads: mean radii of gyration 6.89 / 7.18 / 5.85 cm
#         (about the x / y / z axes, i.e. roll / pitch / yaw)
# Values marked "ours" are documented choices where no source gives a number.
# Cervical level of joint 2 (ours): C4/C5, a mid-cervical level. In [M14]
# (neutral posture) the C4/C5 joint lies (0.0105, 0.0518) m from T1 (x forward, y up):
# |T1 -> C4/C5| = 0.0529 m, 39 % of |T1 -> C0| = |(0.016, 0.135)| = 0.136 m.
# Limitation (ours, as in body_50th_male.yaml): links are straight along their z axis, so the
# forward lean of the cervical column (10.5 mm over link 1 in [M14]) is not represented; the
# total T1 -> C0 length and the head CoM offset from C0 are kept.
# Inertias: the rods are solid cylinders (the model computes their inertia from mass, length and
# radius: I_xx = I_yy = m (3 r^2 + L^2) / 12, I_zz = m r^2 / 2); the head is a uniform solid
# spheroid (semi-axes a = b horizontal, c vertical): I_xx = I_yy = m (a^2 + c^2) / 5,
# I_zz = 2 m a^2 / 5. The semi-axes are those of the uniform solid spheroid whose radii of
# gyration match [B80] (ours: a = b from the mean of the tri-axial solution's two horizontal
# semi-axes, 9.79 and 8.68 cm; c = 12.73 cm): k_roll = k_pitch = 7.04 cm (B80: 6.89 / 7.18),
# k_yaw = 5.85 cm (B80: 5.85). test_published_bodies.py recomputes them.
body:
  subject:
    stature: 1.77        # m, 50th percentile male (as body_50th_male.yaml, ours)
    body_mass: 78.0      # kg
  gravity: 9.81          # m/s^2, standard gravity
  link1:                 # lower neck rod: joint 1 (T1) -> joint 2 (C4/C5)
    mass: 1.3606         # kg, [M14] cerv5 + cerv6 + cerv7 (0.3839 + 0.4542 + 0.5225)
    length: 0.0529       # m, [M14] |T1 -> C4/C5| in neutral
    radius: 0.055        # m, ours (as body_50th_male.yaml: neck circumference ~0.35 m)
  link2:                 # upper neck rod (C4/C5 -> C0/C1) carrying the head
    rod:
      mass: 1.6979       # kg, [M14] cerv1 + cerv2 + cerv3 + cerv4 (0.4180 + 0.5256 + 0.3756 +
      #                    0.3787)
      length: 0.0831     # m, [M14] |T1 -> C0| - |T1 -> C4/C5| = 0.136 - 0.0529
      radius: 0.055      # m, ours (as link1)
    head:
      mass: 3.847                           # kg, [M14] skull (within [B80] 3.66-5.76 kg)
      com: [0.0164, 0.0, 0.1427]            # m from joint 2: [M14] CoM (0.0164, 0.0596) from
      #                                       C0/C1, C0/C1 at 0.0831 m up the rod
      inertia: [0.019052, 0.019052, 0.013166]  # kg m^2 about CoM, x / y (pitch) / z: solid
      #                                       spheroid m = 3.847 kg, a = b = 0.0925, c = 0.1273
      semi_axes: [0.0925, 0.0925, 0.1273]   # m, the spheroid above (ours, from [B80] radii)
  passive:               # optional passive visco-elasticity; the paper uses none
    stiffness: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # N m/rad
    damping: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]     # N m s/rad
    neutral: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]     # rad
  limits:                # run-stopping limits, as body_50th_male.yaml (ours)
    q_min: [-1.2, -0.9, -1.4, -1.2, -0.9, -1.4]   # rad
    q_max: [1.2, 0.9, 1.4, 1.2, 0.9, 1.4]         # rad
    qd_max: [30.0, 30.0, 30.0, 30.0, 30.0, 30.0]  # rad/s
