"""tode on a robot: a RealSense stream, ROS 2 bags in and out, and a 3D log of the results.

- :mod:`tode.robots.frames`: the frame a camera or a bag gives
  (:class:`~tode.robots.frames.RgbdFrame`) and its conversion to the frame loop's
  (:mod:`tode.deploy.loop`: depth in metres once);
- :mod:`tode.robots.realsense`: RealSense cameras and recordings (pyrealsense2, the
  ``realsense`` extra), and writing a recording from frames;
- :mod:`tode.robots.bags`: ROS 2 (and ROS 1) bags read and written with rosbags (the ``ros``
  extra), ``tode complete --bag`` (a bag source and bag sinks of the frame loop);
- :mod:`tode.robots.rerun_log`: the ``.rrd`` 3D log (rerun-sdk, the ``rerun`` extra);
- :mod:`tode.robots.window`: the live window of ``tode live``;
- :mod:`tode.robots.cli_live`: ``tode live``; :mod:`tode.robots.cli_bag`: ``tode complete
  --bag``.

Each optional package is imported only when its feature is used; a missing one is an
:class:`~tode.errors.InputError` naming the extra to install.
"""
