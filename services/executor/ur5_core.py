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

Events carry the session time of the control period they happened in (``Event.at``: the tick
at which the period's command goes out; an arrival at the tick the arm is there), and a
starting segment its library route (``Event.via``). The snapshot carries the prop's path
length since the robot started (``prop_path_m``), summed period by period.

Cost: the twin's clearance checks are skipped where ``ClearanceBound`` certifies them (the arm
cannot have come closer than the joint motion since a measured pose allows), so every decision
is the one the checks would make; geometry of a snapshot at unchanged joints is reused.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from schemas.scene import Scene
from services.executor import ur5
from services.executor.core import Event, RobotSnapshot
from services.executor.library import Library, Limits, Segment, online_segment, plan, zone_speed
from services.executor.robot import CONTROL_HZ, ClearanceBound, RobotInterface, SimUR5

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
        self.bound: ClearanceBound | None = None  # the twin's clearance checks pybullet need not make
        self.at_point: int | None = None
        self.segment: Segment | None = None
        self.segment_t = 0.0  # time into the segment, s
        self.latest: int | None = None
        self.clock: float | None = None  # session time the simulation has reached
        self.last_target_stamp: float | None = None  # when the last target took effect (session time)
        self.last_own_stamp: float | None = None  # the last target's own stamp (they must not go back)
        self.holding = False
        self.stopped = False  # a protective stop: no motion until a new target
        self.preempt_to: int | None = None  # preempt: a target to replan to as soon as it is safe
        self.preempt_wait = 0  # control periods until the next try
        self.prop_path_m = 0.0  # the prop's path length since the robot started, m
        self._path_q: list[float] | None = None  # joints where the path length was last taken
        self._path_p: tuple[float, float, float] | None = None  # the prop there (base frame)
        # the last snapshot's geometry by its joints: (joints, prop, tcp pose, human distance)
        self._geometry: tuple[tuple[float, ...], tuple[float, float, float], tuple[float, ...], float] | None
        self._geometry = None

    def step(self, stamp: float, target: int, now_stamp: float | None = None) -> RobotSnapshot:
        """Advance to ``stamp`` and take ``target``. ``now_stamp`` (real time): the adapter's
        estimate of the session time now; while the arm holds, its clock runs on to it, so a
        target delayed on the way by more than the timeout is seen as stale."""
        if target not in self.library.configurations:
            raise ValueError(f"target {target} is not a point of the scene")
        events: list[Event] = []
        if self.robot is None:  # the robot starts where it is first sent
            self.robot = SimUR5(self.scene, self.library.configurations[target])
            self.twin = SimUR5(self.scene)
            self.bound = ClearanceBound(self.twin)
            self.at_point, self.clock, self.last_target_stamp = target, stamp, stamp
            self._path_q = self.robot.getActualQ()
            self._path_p = ur5.point_position(self._path_q, self.scene.prop_offset)
        assert self.clock is not None and self.last_target_stamp is not None
        if self.last_own_stamp is not None and stamp < self.last_own_stamp:
            raise ValueError(f"stamp {stamp} before the previous target's {self.last_own_stamp}")
        self.last_own_stamp = stamp
        if self.holding and now_stamp is not None:
            self.clock = max(self.clock, now_stamp)  # held: time passes, the arm does not move
        if self.clock - stamp > self.stale_timeout_s:
            # real time: a target delayed on its way for longer than the timeout is stale when it
            # comes (the arm's clock ran on by the wall): it is not acted on, the arm holds
            if not self.holding:
                self._halt()
                self.holding = True
                age = f"target {self.clock - stamp:.3f} s old: holding"
                events.append(Event("hold", self.at_point, target, age, self.clock))
            return self._snapshot(events)
        resuming = self.holding
        if stamp < self.clock:
            stamp = self.clock  # the wall clock ran the arm past this stamp: the target applies now
        if stamp - self.last_target_stamp > self.stale_timeout_s:
            # the robot went on until the last target went stale, then stopped; the rest of the
            # interval is not bridged by motion
            self._advance(self.last_target_stamp + self.stale_timeout_s, events)
            if not self.holding:
                events.append(Event("hold", self.at_point, self.latest, "target stale: holding", self.clock))
            self._halt()
            events.append(Event("resume", self.at_point, target, "fresh target", stamp))
            self.clock = stamp
        elif resuming:  # held (stale in real time): a fresh target again
            events.append(Event("resume", self.at_point, target, "fresh target", stamp))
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

    def restart_clock(self, stamp: float) -> None:
        """The targets' session clock started again (the tracker restarted from its first frame):
        the next target, at ``stamp``, is taken as after a stale gap (hold, then resume from
        where the arm is), not refused as going back in time."""
        if self.robot is None:
            return
        self.clock = stamp
        self.last_target_stamp = stamp - self.stale_timeout_s - PERIOD_S
        self.last_own_stamp = None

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
        return (Event("hold", self.at_point, self.latest, "target stale: holding", self.clock),)

    def stop(self) -> bool:
        """Bring the arm to rest where it is and hold (a cell let go): whether it was moving."""
        if self.robot is None:
            return False
        moving = self.segment is not None
        self._halt()
        self.holding = True
        self.preempt_to = None
        return moving

    def release_geometry(self) -> None:
        """Free the simulation worlds (an idle robot's memory); the next geometry query makes them
        again, the arm where it was, so everything after is as if they had never been freed. The
        clearance bound keeps its measured poses: clearances, not pybullet ids, valid in any world."""
        for sim in (self.robot, self.twin):
            if isinstance(sim, SimUR5):
                sim.release()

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
                events.append(
                    Event("hold", None, self.latest, f"no safe path from here to {self.latest}", self.clock)
                )
                return
        self.segment_t = 0.0
        events.append(Event("segment_start", self.at_point, self.latest, at=self.clock, via=self.segment.via))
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
            certifier=self.bound,
        )
        if isinstance(found, str):
            return False  # not from here: the segment goes on
        interrupted = self.segment
        self.segment, self.segment_t = found, 0.0
        detail = f"preempts {interrupted.start}→{interrupted.end}"
        events.append(Event("segment_start", None, target, detail, self.clock, found.via))
        return True

    def _plan_from_here(self, end: int) -> Segment | None:
        assert self.robot is not None and self.twin is not None
        here = self._here()
        point = self.scene.point(end).position
        speed = zone_speed(self.scene, (float(here[0]), float(here[1]), float(here[2])), point, self.limits)
        q = np.array(self.robot.getActualQ())
        found = plan(
            self.scene, self.twin, q, here, end, self.library.configurations, speed, self.limits, self.bound
        )
        return None if isinstance(found, str) else Segment(None, end, speed, *found)

    def _control_period(self, events: list[Event]) -> None:
        assert self.robot is not None and self.clock is not None
        self._try_preempt(events)
        self._start_if_idle(events)
        segment = self.segment
        if segment is None or self.stopped:
            self.robot.servoJ(self.robot.getActualQ(), *SERVO)  # at rest
            return
        t = min(self.segment_t + PERIOD_S, segment.duration_s)
        q = _sample(segment, t)
        if not self._stoppable_from(q):
            self.robot.stopJ(STOP_DECEL_RAD_S2)
            self._track_path()
            self.segment, self.stopped = None, True
            events.append(
                Event(
                    "protective_stop",
                    segment.start,
                    segment.end,
                    f"within {self.min_clearance_m} m of the person",
                    self.clock,
                )
            )
            return
        self.robot.servoJ(q, *SERVO)
        self._track_path()
        self.segment_t = t
        if t >= segment.duration_s:
            events.append(Event("arrived", segment.start, segment.end, at=self.clock + PERIOD_S))
            self.at_point, self.segment = segment.end, None

    def _stoppable_from(self, q: list[float]) -> bool:
        """Whether commanding ``q`` keeps the arm clear of the person even if it must brake right
        after: the pose itself and the pose a stop from there ends at (stopJ: v²/2a further along
        the motion) are checked on the twin. Holding this every period means a stop — protective
        or for a stale target — never brings the arm closer than the clearance."""
        assert self.robot is not None and self.bound is not None
        velocity = (np.array(q) - np.array(self.robot.getActualQ())) / PERIOD_S
        fastest = float(np.abs(velocity).max())
        braking = velocity * (fastest / STOP_DECEL_RAD_S2) / 2  # every joint brakes in proportion
        poses = np.array([q, np.array(q) + braking / 2, np.array(q) + braking])
        values = self.bound.along(poses, self.min_clearance_m)  # in order, measured unless certified
        return len(values) == len(poses) and not values[-1] < self.min_clearance_m

    def _halt(self) -> None:
        """Decelerate to rest where the robot is; a fresh target then moves it by a path planned
        from there (the interrupted segment is not resumed)."""
        assert self.robot is not None
        if self.segment is not None:
            self.robot.stopJ(STOP_DECEL_RAD_S2)
            self._track_path()
            self.segment = None

    def _track_path(self) -> None:
        """Add the prop's way since the last call to its path length: along the straight joint
        line the arm took (a control period's, or a stop's several), split so each piece is at
        most one period at full joint speed; forward kinematics, no pybullet."""
        assert self.robot is not None and self._path_q is not None and self._path_p is not None
        q = self.robot.getActualQ()
        if q == self._path_q:
            return
        widest = max(abs(a - b) for a, b in zip(q, self._path_q, strict=True))
        pieces = max(1, math.ceil(widest / (ur5.JOINT_SPEED_RAD_S * PERIOD_S) - 1e-9))
        offset, previous = self.scene.prop_offset, self._path_p
        for k in range(1, pieces + 1):
            f = k / pieces
            at = q if k == pieces else [a + (b - a) * f for a, b in zip(self._path_q, q, strict=True)]
            here = ur5.point_position(at, offset)
            self.prop_path_m += math.dist(previous, here)
            previous = here
        self._path_q, self._path_p = q, previous

    def _snapshot(self, events: list[Event]) -> RobotSnapshot:
        assert self.robot is not None
        joints = tuple(self.robot.getActualQ())
        if self._geometry is None or self._geometry[0] != joints:  # at rest nothing changes
            here = self._here()
            prop = (float(here[0]), float(here[1]), float(here[2]))
            distance = float(math.dist(here, self.scene.human.centre) - self.scene.human.radius)
            self._geometry = (joints, prop, tuple(self.robot.getActualTCPPose()), distance)
        _, prop, tcp_pose, distance = self._geometry
        seg = self.segment
        return RobotSnapshot(
            prop=prop,
            joints=joints,
            joint_velocities=tuple(self.robot.getActualQd()),
            tcp_pose=tcp_pose,
            moving=seg is not None and not self.stopped,
            segment_from=seg.start if seg else None,
            segment_to=seg.end if seg else None,
            target=self.latest,
            human_distance_m=distance,
            events=tuple(events),
            prop_path_m=self.prop_path_m,
        )


def _sample(segment: Segment, t: float) -> list[float]:
    """The segment's joints at time ``t``, linear between its samples: ``np.interp`` of each
    joint column, computed for all six at once by the same formula (the same values)."""
    times = segment.t
    j = int(np.searchsorted(times, t, side="right")) - 1  # times[j] <= t < times[j + 1]
    if j < 0:
        return [float(v) for v in segment.q[0]]
    if j >= len(times) - 1 or times[j] == t:
        return [float(v) for v in segment.q[min(j, len(times) - 1)]]
    qa, qb = segment.q[j], segment.q[j + 1]
    slope = (qb - qa) / (times[j + 1] - times[j])
    return (slope * (t - times[j]) + qa).tolist()
