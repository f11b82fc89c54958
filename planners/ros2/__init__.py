"""ROS 2 over DDS without a ROS installation (docs/robot-link.md, "Beside a real robot").

- :mod:`planners.ros2.msgs`: the ROS 2 message types the agent uses, as Cyclone DDS IDL
  structs with ROS 2's DDS type names; CDR byte-identical to rosbags' (tested).
- :mod:`planners.ros2.node`: :class:`Ros2Node` (a participant, ``rt/<name>`` topics, ROS 2's
  sensor-data and reliable QoS, the latest sample per topic with its arrival time) and
  ``loopback.xml``, the ``CYCLONEDDS_URI`` that keeps DDS on this machine.
"""
