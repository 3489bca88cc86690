"""Recording and bags of the headneck stack.

- :mod:`~headneck_bag.recorder_node` (``recorder_node``): records topics to a rosbag2-compatible
  MCAP bag; :mod:`~headneck_bag.bag`: bag reading, writing, repair and message definitions;
  :mod:`~headneck_bag.bag_cli` (``bag``): info, play, repair.
- :mod:`~headneck_bag.inspect` (``topic``): live topic inspection (list, echo, hz, info).
- :mod:`~headneck_bag.trial_summary`: a trial's numbers read from its bag.
- :mod:`~headneck_bag.live_bridge` (ROS-free): topics served over the Foxglove WebSocket
  protocol, used by ``bag play --live`` and the live view node (headneck_monitor), with
  :mod:`~headneck_bag.live_tf` (ROS-free: the /tf it derives from the plant's poses);
  :mod:`~headneck_bag.live_client`: a protocol client of our own (tests, benchmarks).
"""
