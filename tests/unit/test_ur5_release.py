"""Freeing an idle UR5's pybullet worlds changes nothing: the worlds are made again on the next
geometry query, the arm where it was; the executor adapter frees a held cell's worlds after
``idle_release_s`` and keeps only running cells in its idle loop."""

from __future__ import annotations

import types
from typing import Any, cast

import numpy as np
import pytest

from schemas.messages import TargetDecision
from schemas.scene import load_scene
from services.executor.core import RobotSnapshot
from services.executor.library import Library
from services.executor.robot import SimUR5
from services.executor.ur5_core import UR5Executor
from services.runtime import Node, Received

pytestmark = pytest.mark.unit
SCENE = load_scene()
FRAME_S = 1.0 / 34.0


def test_a_released_sim_answers_as_before_in_a_new_world(library: Library) -> None:
    sim = SimUR5(SCENE)
    q = library.configurations[12]

    def geometry() -> tuple[Any, ...]:
        position, rotation = sim.link_pose("prop")
        return (
            sim.human_clearance_m(),
            sim.self_collision(),
            tuple(sim.prop_position()),
            tuple(position),
            rotation.tobytes(),
            dict(sim.links),
        )

    sim.place(q)
    before = geometry()
    sim.release()
    assert sim._client is None and np.array_equal(sim.q, q)
    other = SimUR5(SCENE)
    other.place(library.configurations[2])
    other.human_clearance_m()  # another world now holds the client id the first one had
    assert geometry() == before and sim._client is not None
    sim.release()
    sim.release()  # twice is harmless
    sim.servoJ(list(library.configurations[2]))  # moved while released: placed there on reconnect
    other.place(sim.q)
    assert sim.human_clearance_m() == other.human_clearance_m()
    sim.close()
    other.close()


DETECTIONS = [(0.0, 2), (0.1, 11), (1.0, 3), (2.5, 12), (3.0, 24), (4.5, 1), (6.0, 14)]


def _trial(library: Library, mode: str, release: bool) -> tuple[list[RobotSnapshot], set[str]]:
    """Frames every 1/34 s through ``DETECTIONS``, a stale gap, a protective stop; with ``release``
    the worlds are freed after many frames: at rest, mid-segment, while a preempt is pending."""
    executor = UR5Executor(SCENE, library, mode=mode)  # type: ignore[arg-type]
    snaps: list[RobotSnapshot] = []
    released: set[str] = set()

    def maybe_release(k: int) -> None:
        if not release:
            return
        states = {
            "rest": executor.segment is None,
            "segment": executor.segment is not None,
            "preempt": executor.preempt_to is not None,
            "stopped": executor.stopped,
            "held": executor.holding,
        }
        if k % 4 == 0 or states["preempt"] or states["held"] or states["stopped"]:
            executor.release_geometry()
            released.update(name for name, on in states.items() if on)

    snaps.append(executor.step(0.0, 2))
    executor.min_clearance_m = 0.09  # some way passes closer: a protective stop
    pending, current, k = list(DETECTIONS), 2, 1
    while k * FRAME_S <= 9.0:
        t = k * FRAME_S
        while pending and pending[0][0] <= t:
            current = pending.pop(0)[1]
        maybe_release(k)
        snaps.append(executor.step(t, current))
        k += 1
    # a stale gap mid-segment: held between targets, then on from there
    snaps.append(executor.step(9.5, 3))
    maybe_release(0)
    events = executor.hold_if_stale(10.2)
    assert [e.kind for e in events] == ["hold"]
    maybe_release(0)
    for j in range(1, 200):
        snaps.append(executor.step(11.0 + j * FRAME_S, 24 if j < 20 else 2))
        maybe_release(j)
    executor.close()
    return snaps, released


@pytest.mark.parametrize("mode", ["complete", "preempt"])
def test_releasing_the_worlds_changes_no_event_and_no_joint(library: Library, mode: str) -> None:
    kept, _ = _trial(library, mode, release=False)
    freed, released = _trial(library, mode, release=True)
    assert {"rest", "segment", "held"} <= released
    if mode == "preempt":
        assert "preempt" in released
    assert any(e.kind == "protective_stop" for s in kept for e in s.events) or mode == "preempt"
    assert len(kept) == len(freed)
    for a, b in zip(kept, freed, strict=True):
        assert a == b  # events (kind, points, detail, time, route), joints, geometry: exactly equal


class _FakeNode:
    def __init__(self) -> None:
        self.handlers: list[Any] = []
        self.published: list[Any] = []

    def subscribe(self, stream: Any, handler: Any, **_: Any) -> None:
        self.handlers.append(handler)

    def at_close(self, callback: Any) -> None:
        pass

    def reject(self, key: str, err: Any) -> None:
        raise AssertionError(f"rejected {key}: {err}")

    def publisher(self, stream: Any, cell: str | None = None) -> Any:
        return types.SimpleNamespace(put=self.published.append)

    def cell_publisher(self, stream: Any, cell: str) -> Any:
        return types.SimpleNamespace(put=self.published.append, next_seq=lambda: len(self.published))

    def on_cell_expired(self, callback: Any) -> None:
        pass


def _target(cell: str, seq: int, stamp: float, point: int) -> tuple[TargetDecision, Received]:
    message = TargetDecision(
        cell=cell,
        seq=seq,
        stamp=stamp,
        frame_seq=seq,
        frame_wall=0.0,
        recv_wall=0.0,
        pub_wall=0.0,
        strategy="test",
        point=point,
        kind="interaction",
        rule="nn",
        hand_used=(0.0, 0.0, 0.0),
    )
    return message, Received(f"hri/{cell}/target", cell, 0.0, None, b"")


def _adapter_run(
    monkeypatch: pytest.MonkeyPatch, clock: str, idle_release_s: float
) -> tuple[list[dict[str, Any]], list[tuple[str, int, int]]]:
    """The adapter on one cell: two targets, 2 s without one (20 ms ticks), 5 s more, then targets
    again. The messages it published (less their wall time) and what happened at checkpoints."""
    import services.executor.__main__ as adapter

    wall = [100.0]
    monkeypatch.setattr(adapter, "time", types.SimpleNamespace(monotonic=lambda: wall[0]))
    made: list[Any] = []

    class Recording(UR5Executor):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.idle_calls = self.releases = 0
            made.append(self)

        def advance(self, now_stamp: float) -> Any:
            self.idle_calls += 1
            return super().advance(now_stamp)

        def hold_if_stale(self, now_stamp: float) -> Any:
            self.idle_calls += 1
            return super().hold_if_stale(now_stamp)

        def release_geometry(self) -> None:
            self.releases += 1
            super().release_geometry()

    monkeypatch.setattr(adapter, "UR5Executor", Recording)
    settings = adapter.ExecutorSettings(
        clock=clock,  # type: ignore[arg-type]
        stale_timeout_s=0.5,
        idle_release_s=idle_release_s,
    )
    node = _FakeNode()
    on_idle = adapter.build(cast(Node, node), settings)
    assert on_idle is not None
    (on_target,) = node.handlers
    checkpoints = []

    def tick(seconds: float) -> None:
        wall[0] += seconds
        on_idle()

    def checkpoint(name: str) -> None:
        (robot,) = made
        checkpoints.append((name, robot.idle_calls, robot.releases))

    on_target(*_target("c1", 0, 0.0, 2))
    wall[0] += FRAME_S
    on_target(*_target("c1", 1, FRAME_S, 11))  # heading for 11 when the targets stop
    for _ in range(100):
        tick(0.02)
    checkpoint("held")
    for _ in range(20):
        tick(0.02)
    checkpoint("held, later")
    tick(1.0)
    checkpoint("3 s")
    tick(5.0)
    checkpoint("8 s")
    for k in range(2, 40):
        wall[0] += FRAME_S
        on_target(*_target("c1", k, 8.0 + k * FRAME_S, 24))
        tick(0.002)
        tick(0.004)
    checkpoint("running")
    made[0].close()
    published = [m.model_dump(exclude={"pub_wall"}) for m in node.published]
    return published, checkpoints


@pytest.mark.parametrize("clock", ["frames", "wall"])
def test_the_adapter_holds_then_frees_an_idle_cell_and_goes_on_from_its_joints(
    library: Library, monkeypatch: pytest.MonkeyPatch, clock: str
) -> None:
    freed, checkpoints = _adapter_run(monkeypatch, clock, idle_release_s=3.0)
    kept, kept_checkpoints = _adapter_run(monkeypatch, clock, idle_release_s=1e9)
    assert freed == kept  # every state and event exactly as if the worlds had stayed
    (_, held, released), (_, later, _), (_, _, at_3), (_, _, at_8), (_, running, _) = checkpoints
    assert released == 0 and at_3 == 1 and at_8 == 1  # freed once, when 3 s old
    assert later == held  # held: out of the idle loop until a new target
    if clock == "wall":
        assert running > held  # a new target: back in the loop
    else:  # the frames' clock: nothing happens between targets (the gap is held in step)
        assert running == held == 0
    assert [c[2] for c in kept_checkpoints] == [0] * 5
    events = [m["event"] for m in freed if "event" in m]
    assert events[:2] == ["segment_start", "hold"] and "resume" in events
