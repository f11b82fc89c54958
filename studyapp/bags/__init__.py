"""ROS 2 bags of trial logs (``rosbags``): export a run, import a bag recorded on a robot.

Export (:mod:`studyapp.bags.export`), MCAP by default or sqlite3, message definitions of ROS 2
Humble or Jazzy (``distro``, default Jazzy):

- ``/odom`` ``nav_msgs/msg/Odometry``: pose (frame ``odom`` = the field frame), twist in
  ``base_link``: linear from the sample's velocity, ``angular.z`` the heading's rate (central
  differences of the logged heading: what the robot turned, not what it was told);
- ``/cmd_vel`` ``geometry_msgs/msg/Twist``: unicycle linear.x = v, angular.z = omega;
  holonomic linear.x/y = vx/vy (field frame); samples without a command have none;
- ``/scan`` ``sensor_msgs/msg/LaserScan``: only when recorded; the downsampled points binned
  into 360 beams around the robot;
- ``/groups`` ``visualization_msgs/msg/MarkerArray``: DELETEALL, then one closed LINE_STRIP
  per group space;
- ``/events`` ``std_msgs/msg/String``: JSON ``{"kind", "detail", "t_s"}``, in time order.

Timestamps: the run's start (UTC) + ``t_s``; the whole bag is written in log-time order.

Import (:mod:`studyapp.bags.importer`, :mod:`studyapp.bags.unpack`): a zipped bag folder, or
a bare ``.mcap`` / ``.db3``; types and message counts checked, nothing stored on any error.
"""

from studyapp.bags.export import (
    PLUGINS,
    Storage,
    epoch_ns,
    export_run_zip,
    write_run_bag,
    yaw_rate,
    zip_folder,
)
from studyapp.bags.importer import BagImport, RecordedBag, import_bag, import_upload, read_bag
from studyapp.bags.messages import (
    DEFAULT_DISTRO,
    IMPORT_TYPES,
    STORES,
    TOPICS,
    BagError,
    Distro,
    Msgs,
    typestore,
)
from studyapp.bags.unpack import UnpackLimits, unpack

__all__ = ["DEFAULT_DISTRO", "IMPORT_TYPES", "PLUGINS", "STORES", "TOPICS", "BagError",
           "BagImport", "Distro", "Msgs", "RecordedBag", "Storage", "UnpackLimits",
           "epoch_ns", "export_run_zip", "import_bag", "import_upload", "read_bag",
           "typestore", "unpack", "write_run_bag", "yaw_rate", "zip_folder"]
