"""Trunk perturbation signals and the player node.

- :mod:`perturbation_player.signals` (ROS-free, numpy + yaml): ``load_profile(name_or_path,
  n_periods=None)`` -> :class:`~perturbation_player.signals.Profile` with ``duration``,
  ``samples(dt)``, ``at(t)``, ``excited_frequencies``, ``period``, ``analysis_window``,
  ``crest_factor``; ``load_csv``, ``write_csv``, ``load_source``; ``ProfileError``.
- :mod:`perturbation_player.bag_source` (mcap + mcap_ros2): ``load_bag(path, topic)``.
- :mod:`perturbation_player.timing` (ROS-free): tick bookkeeping of the node.
- :mod:`perturbation_player.player_node`: publishes geometry_msgs/AccelStamped on
  /trunk/accel (real time or lockstep on /clock).
"""
