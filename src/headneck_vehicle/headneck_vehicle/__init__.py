"""Vehicle and phone IMU recordings as the trunk perturbation of the stack (ROS-free core).

- :mod:`headneck_vehicle.recording`: the IMU CSV read and checked (units, axes, gaps, rate);
- :mod:`headneck_vehicle.mount`: the device's mounting found from gravity, speed and turns;
- :mod:`headneck_vehicle.trunk`: gravity, lever arm to the seat, resampling to 200 Hz;
- :mod:`headneck_vehicle.cli`: ``vehicle import``.
"""
