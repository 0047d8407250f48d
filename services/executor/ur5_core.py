"""Executor core on the UR5: library trajectories played at 125 Hz, advanced to each frame's stamp.

Mode ``complete`` is the paper's (§IV-D, §VI-A.2): the segment being executed finishes, then the
robot goes to the latest target; targets that came and went meanwhile are dropped. Mode
``preempt`` (beyond the paper): a new target while moving replans at once from the current joint
positions and velocities with a jerk-limited trajectory (ruckig), keeping the joint limits and the
zone speed and checked like the library's; where no such trajectory exists the segment goes on as
in ``complete``. Time is the
frames' session time: ``step(stamp, target)`` runs the 125 Hz control loop (``servoJ`` on the
robot interface) up to ``stamp``, so an accelerated replay moves the robot exactly as real time.
Safety that no message can switch off: a gap in targets longer than ``stale_timeout_s`` is not
bridged by motion (the robot stops and holds until a fresh target); a control period that would
bring any part of the robot within ``min_clearance_m`` of the human sphere — at the period's pose
or where braking from it would end — is not commanded: the arm is stopped (``stopJ``) — a
protective stop, said on the event stream; motion resumes only toward a new target. The arm
is driven only through ur_rtde-shaped calls (``RobotInterface``); geometry comes from a pybullet
twin placed at its actual joints, so a real UR5 can be driven the same way.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from schemas.scene import Scene
from services.executor.core import Event, RobotSnapshot
from services.executor.library import Library, Limits, Segment, online_segment, plan, zone_speed
from services.executor.robot import CONTROL_HZ, RobotInterface, SimUR5

PERIOD_S = 1.0 / CONTROL_HZ
# servoJ's (speed, acceleration, time, lookahead_time, gain) as ur_rtde takes them; UR ignores speed
# and acceleration for servoJ, time is one control period
SERVO = (0.0, 0.0, PERIOD_S, 0.1, 300.0)
STOP_DECEL_RAD_S2 = 2.0  # stopJ's deceleration of the fastest joint
PREEMPT_RETRY = 12  # control periods between tries to replan (≈ 0.1 s)


class UR5Executor:
    name = "ur5-pybullet"

    def __init__(
        self,
        scene: Scene,
        library: Library,
        mode: Literal["complete", "preempt"] = "complete",
        stale_timeout_s: float = 0.5,
        limits: Limits | None = None,
    ) -> None:
        self.scene = scene
        self.library = library
        self.mode = mode
        self.stale_timeout_s = stale_timeout_s
        self.limits = limits or Limits()
        self.min_clearance_m = self.limits.min_clearance_m
        # the arm is driven only through ur_rtde-shaped calls; geometry (clearance, prop position,
        # planning checks) comes from a twin placed at the arm's actual joints
        self.robot: RobotInterface | None = None
        self.twin: SimUR5 | None = None
        self.at_point: int | None = None
        self.segment: Segment | None = None
        self.segment_t = 0.0  # time into the segment, s
        self.latest: int | None = None
        self.clock: float | None = None  # session time the simulation has reached
        self.last_target_stamp: float | None = None
        self.holding = False
        self.stopped = False  # a protective stop: no motion until a new target
        self.preempt_to: int | None = None  # preempt: a target to replan to as soon as it is safe
        self.preempt_wait = 0  # control periods until the next try

    def step(self, stamp: float, target: int) -> RobotSnapshot:
        if target not in self.library.configurations:
            raise ValueError(f"target {target} is not a point of the scene")
        events: list[Event] = []
        if self.robot is None:  # the robot starts where it is first sent
            self.robot = SimUR5(self.scene, self.library.configurations[target])
            self.twin = SimUR5(self.scene)
            self.at_point, self.clock, self.last_target_stamp = target, stamp, stamp
        assert self.clock is not None and self.last_target_stamp is not None
        if stamp < self.clock:
            if stamp < (self.last_target_stamp or stamp):
                raise ValueError(f"stamp {stamp} before the previous target's {self.last_target_stamp}")
            stamp = self.clock  # the wall clock ran the arm past this stamp: the target applies now
        if stamp - self.last_target_stamp > self.stale_timeout_s:
            # the robot went on until the last target went stale, then stopped; the rest of the
            # interval is not bridged by motion
            self._advance(self.last_target_stamp + self.stale_timeout_s, events)
            if not self.holding:
                events.append(Event("hold", self.at_point, self.latest, "target stale: holding"))
            self._halt()
            events.append(Event("resume", self.at_point, target, "fresh target"))
            self.clock = stamp
        self._advance(stamp, events)  # up to this target's stamp the previous target holds
        self.holding = False
        if target != self.latest:
            self.stopped = False  # a new target lifts a protective stop
            if self.mode == "preempt" and self.segment is not None and target != self.segment.end:
                self.preempt_to, self.preempt_wait = target, 0
                self._try_preempt(events)
        self.latest, self.last_target_stamp = target, stamp
        self._start_if_idle(events)
        return self._snapshot(events)

    def _advance(self, until: float, events: list[Event]) -> None:
        """Run the 125 Hz control loop up to session time ``until``."""
        assert self.clock is not None
        while self.clock + PERIOD_S <= until + 1e-12:
            self._control_period(events)
            self.clock += PERIOD_S

    def advance(self, now_stamp: float) -> tuple[Event, ...]:
        """Run the control loop up to session time ``now_stamp`` between targets (real time: the
        adapter calls this every control period, so servoJ goes out at 125 Hz of wall time); past
        the stale timeout the robot stops and holds instead."""
        if self.robot is None or self.last_target_stamp is None or self.clock is None:
            return ()
        if now_stamp - self.last_target_stamp > self.stale_timeout_s:
            return self.hold_if_stale(now_stamp)
        events: list[Event] = []
        self._advance(now_stamp, events)
        return tuple(events)

    def hold_if_stale(self, now_stamp: float) -> tuple[Event, ...]:
        """Called between targets: past the timeout the robot stops and holds."""
        if self.robot is None or self.last_target_stamp is None or self.holding:
            return ()
        if now_stamp - self.last_target_stamp <= self.stale_timeout_s:
            return ()
        self._advance(self.last_target_stamp + self.stale_timeout_s, [])
        self._halt()
        self.holding = True
        return (Event("hold", self.at_point, self.latest, "target stale: holding"),)

    def close(self) -> None:
        for sim in (self.robot, self.twin):
            if isinstance(sim, SimUR5):
                sim.close()

    # -- internals ------------------------------------------------------------------------------

    def _start_if_idle(self, events: list[Event]) -> None:
        if self.segment is not None or self.stopped or self.holding or self.latest in (None, self.at_point):
            return
        if self.at_point is not None:
            self.segment = self.library.segment(self.at_point, self.latest)
        else:  # stopped between points: a path from here, planned and checked as the library's are
            self.segment = self._plan_from_here(self.latest)
            if self.segment is None:
                self.stopped = True
                events.append(Event("hold", None, self.latest, f"no safe path from here to {self.latest}"))
                return
        self.segment_t = 0.0
        events.append(Event("segment_start", self.at_point, self.latest))
        self.at_point = None

    def _try_preempt(self, events: list[Event]) -> None:
        """Replan to ``preempt_to`` if a safe trajectory exists from here; else try again in
        ``PREEMPT_RETRY`` periods (while turning at speed the TCP would pass the zone speed, or the
        new path would pass too close to the person; a little later it need not)."""
        if self.preempt_to is None or self.segment is None:
            self.preempt_to = None
            return
        if self.preempt_wait > 0:
            self.preempt_wait -= 1
            return
        if self._preempt(self.preempt_to, events):
            self.preempt_to = None
        else:
            self.preempt_wait = PREEMPT_RETRY

    def _here(self) -> np.ndarray:
        """The prop's centre now (the twin placed at the arm's actual joints)."""
        assert self.robot is not None and self.twin is not None
        self.twin.place(self.robot.getActualQ())
        return self.twin.prop_position()

    def _preempt(self, target: int, events: list[Event]) -> bool:
        assert self.robot is not None and self.twin is not None and self.segment is not None
        here = self._here()
        speed = zone_speed(
            self.scene,
            (float(here[0]), float(here[1]), float(here[2])),
            self.scene.point(target).position,
            self.limits,
        )
        found = online_segment(
            self.scene,
            self.twin,
            np.array(self.robot.getActualQ()),
            np.array(self.robot.getActualQd()),
            target,
            self.library.configurations,
            speed,
            self.limits,
        )
        if isinstance(found, str):
            return False  # not from here: the segment goes on
        interrupted = self.segment
        self.segment, self.segment_t = found, 0.0
        events.append(Event("segment_start", None, target, f"preempts {interrupted.start}→{interrupted.end}"))
        return True

    def _plan_from_here(self, end: int) -> Segment | None:
        assert self.robot is not None and self.twin is not None
        here = self._here()
        point = self.scene.point(end).position
        speed = zone_speed(self.scene, (float(here[0]), float(here[1]), float(here[2])), point, self.limits)
        q = np.array(self.robot.getActualQ())
        found = plan(self.scene, self.twin, q, here, end, self.library.configurations, speed, self.limits)
        return None if isinstance(found, str) else Segment(None, end, speed, *found)

    def _control_period(self, events: list[Event]) -> None:
        assert self.robot is not None
        self._try_preempt(events)
        self._start_if_idle(events)
        segment = self.segment
        if segment is None or self.stopped:
            self.robot.servoJ(self.robot.getActualQ(), *SERVO)  # at rest
            return
        t = min(self.segment_t + PERIOD_S, segment.duration_s)
        q = [float(np.interp(t, segment.t, segment.q[:, j])) for j in range(6)]
        if not self._stoppable_from(q):
            self.robot.stopJ(STOP_DECEL_RAD_S2)
            self.segment, self.stopped = None, True
            events.append(
                Event(
                    "protective_stop",
                    segment.start,
                    segment.end,
                    f"within {self.min_clearance_m} m of the person",
                )
            )
            return
        self.robot.servoJ(q, *SERVO)
        self.segment_t = t
        if t >= segment.duration_s:
            events.append(Event("arrived", segment.start, segment.end))
            self.at_point, self.segment = segment.end, None

    def _stoppable_from(self, q: list[float]) -> bool:
        """Whether commanding ``q`` keeps the arm clear of the person even if it must brake right
        after: the pose itself and the pose a stop from there ends at (stopJ: v²/2a further along
        the motion) are checked on the twin. Holding this every period means a stop — protective
        or for a stale target — never brings the arm closer than the clearance."""
        assert self.robot is not None and self.twin is not None
        velocity = (np.array(q) - np.array(self.robot.getActualQ())) / PERIOD_S
        fastest = float(np.abs(velocity).max())
        braking = velocity * (fastest / STOP_DECEL_RAD_S2) / 2  # every joint brakes in proportion
        for pose in (np.array(q), np.array(q) + braking / 2, np.array(q) + braking):
            self.twin.place(pose)
            if self.twin.human_clearance_m() < self.min_clearance_m:
                return False
        return True

    def _halt(self) -> None:
        """Decelerate to rest where the robot is; a fresh target then moves it by a path planned
        from there (the interrupted segment is not resumed)."""
        assert self.robot is not None
        if self.segment is not None:
            self.robot.stopJ(STOP_DECEL_RAD_S2)
            self.segment = None

    def _snapshot(self, events: list[Event]) -> RobotSnapshot:
        assert self.robot is not None
        prop = self._here()
        seg = self.segment
        return RobotSnapshot(
            prop=(float(prop[0]), float(prop[1]), float(prop[2])),
            joints=tuple(self.robot.getActualQ()),
            joint_velocities=tuple(self.robot.getActualQd()),
            tcp_pose=tuple(self.robot.getActualTCPPose()),
            moving=seg is not None and not self.stopped,
            segment_from=seg.start if seg else None,
            segment_to=seg.end if seg else None,
            target=self.latest,
            human_distance_m=float(math.dist(prop, self.scene.human.centre) - self.scene.human.radius),
            events=tuple(events),
        )
