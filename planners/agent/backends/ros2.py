"""The ``ros2`` backend: a ROS 2 robot over DDS, as an ordinary ROS 2 node (no ROS install).

:class:`Ros2Backend` joins ROS 2 domain ``settings.ros_domain_id`` through Cyclone DDS
(:class:`planners.ros2.node.Ros2Node`; the network from ``CYCLONEDDS_URI``) and

- subscribes ``settings.scan_topic`` (``sensor_msgs/msg/LaserScan``, the robot's base frame,
  sensor-data QoS) and ``settings.odom_topic`` (``nav_msgs/msg/Odometry``, reliable); the odom
  frame is the agent's world frame (``settings.field`` is given in it);
- optionally ``settings.people_topic`` (``people_msgs/msg/People``, reliable): people in the
  odom frame (``header.frame_id`` the odom frame's or empty) or in the base frame
  (``frame_id`` = ``/odom``'s ``child_frame_id`` or the scan's frame), ids from a stable
  name -> int map (first name seen is 1);
- publishes ``settings.cmd_topic`` (``geometry_msgs/msg/Twist``, reliable): ``linear.x = v``,
  ``angular.z = omega``, clipped to ``v_max_mps`` / ``omega_max_radps``.

``observe`` takes the newest message of each stream (the node's reader thread keeps them):
pose and velocity from ``/odom``, the scan's beams within ``[range_min, range_max]`` turned
into odom-frame points with the newest odom pose, ``t_s`` = wall seconds since ``reset`` times
``settings.speed`` (1 on a robot; the DDS robot-sim of a rehearsal runs ``speed`` times real
time too), ``sensor_age_s = {"scan": ..., "odom": ...}`` in wall seconds (``inf`` before the
first message; the runner pauses a run on a stale stream), ``people_truth`` None.

``reset`` announces the run's set-up on :data:`TRIAL_TOPIC` (``std_msgs/msg/String``, JSON
``{"id", "scenario", "start_positions", "seed", "goal"}``; a rosbag of the robot records it).
When something subscribes there it waits up to :data:`TRIAL_ACK_WAIT_S` for the answer on
:data:`TRIAL_READY_TOPIC` (``crowdnav robot-sim --ros2`` resets its field to the set-up and
answers ``{"id", "stamp_s"}``) and then for an ``/odom`` stamped at or after ``stamp_s``; a
real robot does not answer and is not waited for. It waits up to :data:`FIRST_ODOM_WAIT_S`
for ``/odom`` (the run's start pose is the robot's, not the request's ``robot_start``);
without it the run is refused (409, naming the topic and domain). ``halt`` publishes a zero
Twist at once from any thread; ``close`` publishes a zero Twist, then deletes the participant.
The base must still keep its own ``/cmd_vel`` time-out (docs/robot-link.md): a process that
dies sends nothing.
"""

from __future__ import annotations

import json
import math
import secrets
import threading
import time

import numpy as np

from planners.agent.backends.base import (
    ZERO,
    CommandLog,
    People,
    RobotObservation,
    RunSetup,
)
from planners.agent.settings import AgentSettings
from planners.errors import ConfigError, CrowdNavError, RunConflictError
from planners.ros2 import msgs
from planners.ros2.convert import odom_pose, odom_velocity, scan_points, to_world
from planners.ros2.node import RELIABLE, SENSOR_DATA, Ros2Node
from planners.types import Action, Kinematics, UnicycleAction

__all__ = ["FIRST_ODOM_WAIT_S", "TRIAL_ACK_WAIT_S", "TRIAL_READY_TOPIC", "TRIAL_TOPIC",
           "Ros2Backend", "twist_of"]

#: how long ``reset`` waits for the first ``/odom`` before it refuses the run (s)
FIRST_ODOM_WAIT_S = 3.0
#: a run's set-up is announced here at its start, and a simulated robot answers here
TRIAL_TOPIC = "/crowdnav/trial"
TRIAL_READY_TOPIC = "/crowdnav/trial_ready"
#: how long ``reset`` waits for that answer when something subscribes to the set-up (s)
TRIAL_ACK_WAIT_S = 1.0


def twist_of(action: UnicycleAction, v_max_mps: float, omega_max_radps: float) -> msgs.Twist:
    """The ``Twist`` of a unicycle command, clipped to the limits."""
    v = float(np.clip(action.v_mps, -v_max_mps, v_max_mps))
    w = float(np.clip(action.omega_radps, -omega_max_radps, omega_max_radps))
    return msgs.Twist(linear=msgs.Vector3(v, 0.0, 0.0), angular=msgs.Vector3(0.0, 0.0, w))


class Ros2Backend:
    """A ROS 2 robot over DDS (see the module docstring).

    Parameters
    ----------
    settings : the agent's settings (topics, domain, limits, ``speed``).
    """

    name = "ros2"
    kinematics: Kinematics = "unicycle"

    def __init__(self, settings: AgentSettings) -> None:
        self.settings = settings
        self.log = CommandLog()
        self._lock = threading.Lock()  # the writer: control loop, safety thread, close
        self._closed = False
        self._t0 = time.monotonic()
        self._people_ids: dict[str, int] = {}
        s = settings
        self._node = Ros2Node(s.ros_domain_id)
        self._node.subscribe(s.scan_topic, msgs.LaserScan, SENSOR_DATA)
        self._node.subscribe(s.odom_topic, msgs.Odometry, RELIABLE)
        if s.people_topic is not None:
            self._node.subscribe(s.people_topic, msgs.People, RELIABLE)
        self._node.advertise(s.cmd_topic, msgs.Twist, RELIABLE)
        self._acks: dict[str, float] = {}
        self._node.advertise(TRIAL_TOPIC, msgs.String, RELIABLE)
        self._node.subscribe(TRIAL_READY_TOPIC, msgs.String, RELIABLE, on_message=self._on_ack)

    def _on_ack(self, message: msgs.String) -> None:
        try:
            ack = json.loads(message.data)
            trial_id, stamp = str(ack["id"]), float(ack["stamp_s"])
        except (ValueError, KeyError, TypeError):
            return
        with self._lock:
            self._acks = {trial_id: stamp}

    @property
    def node(self) -> Ros2Node:
        return self._node

    def _t_s(self) -> float:
        return (time.monotonic() - self._t0) * self.settings.speed

    def reset(self, setup: RunSetup) -> RobotObservation:
        """Announce the run, start its clock; wait for ``/odom`` (the start pose is the
        robot's) that shows the announced field when a simulated robot answers."""
        s = self.settings
        since = self._announce(setup)
        deadline = time.monotonic() + FIRST_ODOM_WAIT_S
        while not self._odom_since(since) and time.monotonic() < deadline:
            time.sleep(0.005)
        if not self._odom_since(since):
            raise RunConflictError(
                f"no {s.odom_topic} (nav_msgs/msg/Odometry) from the robot for "
                f"{FIRST_ODOM_WAIT_S:g} s on ROS domain {s.ros_domain_id}: is it running, on "
                "this domain and network (CYCLONEDDS_URI)?")
        self._t0 = time.monotonic()
        return self.observe()

    def _announce(self, setup: RunSetup) -> float:
        """Publish the set-up on TRIAL_TOPIC; the answer's stamp (-inf without one)."""
        trial_id = secrets.token_hex(6)
        self._node.publish(TRIAL_TOPIC, msgs.String(data=json.dumps({
            "id": trial_id, "scenario": setup.scenario,
            "start_positions": list(setup.start_positions), "seed": setup.seed,
            "goal": list(setup.goal_m)})))
        if not self._node.matched_subscribers(TRIAL_TOPIC):
            return -math.inf
        deadline = time.monotonic() + TRIAL_ACK_WAIT_S
        while time.monotonic() < deadline:
            with self._lock:
                stamp = self._acks.get(trial_id)
            if stamp is not None:
                return stamp
            time.sleep(0.005)
        return -math.inf

    def _odom_since(self, stamp_s: float) -> bool:
        odom, _ = self._node.latest(self.settings.odom_topic)
        if odom is None:
            return False
        t = odom.header.stamp
        return bool(t.sec + t.nanosec * 1e-9 >= stamp_s)

    def _people(self, pose: np.ndarray, odom: msgs.Odometry,
                scan: msgs.LaserScan | None) -> People | None:
        topic = self.settings.people_topic
        if topic is None:
            return None
        people, _ = self._node.latest(topic)
        if people is None or not people.people:
            return People.empty()
        ids = []
        for person in people.people:
            ids.append(self._people_ids.setdefault(person.name, len(self._people_ids) + 1))
        pos = np.array([[p.position.x, p.position.y] for p in people.people], float)
        vel = np.array([[p.velocity.x, p.velocity.y] for p in people.people], float)
        base_frames = {odom.child_frame_id} | ({scan.header.frame_id} if scan else set())
        if people.header.frame_id and people.header.frame_id in base_frames - {""}:
            pos = to_world(pos, pose)
            vel = to_world(vel, np.array([0.0, 0.0, pose[2]]))
        return People(np.array(ids, dtype=np.int64), pos, vel)

    def observe(self) -> RobotObservation:
        s = self.settings
        now = time.monotonic()
        odom, t_odom = self._node.latest(s.odom_topic)
        scan, t_scan = self._node.latest(s.scan_topic)
        if odom is None:
            raise CrowdNavError(f"no {s.odom_topic} from the robot yet")
        pose = odom_pose(odom)
        vel = odom_velocity(odom, float(pose[2]))
        points = to_world(scan_points(scan), pose) if scan is not None else None
        return RobotObservation(
            t_s=(now - self._t0) * s.speed, pose=pose, vel_mps=vel, scan_m=points,
            people_truth=None, people_tracked=self._people(pose, odom, scan),
            sensor_age_s={"scan": now - t_scan, "odom": now - t_odom},
        )

    def _publish(self, action: UnicycleAction) -> None:
        s = self.settings
        twist = twist_of(action, s.v_max_mps, s.omega_max_radps)
        with self._lock:
            if self._closed:
                return
            self.log.add(self._t_s(), action)
            self._node.publish(s.cmd_topic, twist)

    def command(self, action: Action) -> None:
        """Publish ``action`` (a ``UnicycleAction``) as a Twist."""
        if not isinstance(action, UnicycleAction):
            raise ConfigError(f"a ROS 2 robot takes (v, omega) on {self.settings.cmd_topic}; "
                              f"got a {action.kind} command")
        self._publish(action)

    def halt(self) -> None:
        """A zero Twist now (any thread)."""
        self._publish(ZERO)

    def close(self) -> None:
        """A zero Twist, then the participant is deleted (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self.log.add(self._t_s(), ZERO)
            self._node.publish(self.settings.cmd_topic,
                               twist_of(ZERO, math.inf, math.inf))
            self._closed = True
        self._node.close()
