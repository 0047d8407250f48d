"""The runtime over real Zenoh sessions on loopback (a router on a free port, unique cells)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from types import SimpleNamespace
from typing import Any

import msgpack
import pytest
import zenoh

from schemas import keys
from schemas.codec import Rejection, decode, encode
from schemas.messages import HandPrediction, ServiceConfig, ServiceStatus, TrackerFrame
from schemas.timing import FRAME_PERIOD_S
from services.runtime import Node, Received, ServiceSettings, open_session
from services.runtime.lineage import Lineage
from services.runtime.service import answer_with
from tests.conftest import unique_cell, wait_until

pytestmark = pytest.mark.zenoh


@pytest.fixture
def router(endpoint: str) -> Iterator[str]:
    session = open_session("router", listen=[endpoint])
    yield endpoint
    session.close()


@pytest.fixture
def cell() -> str:
    return unique_cell()


def node(service: str, cell: str, endpoint: str) -> Node:
    return Node(service, ServiceSettings(cell=cell, connect=[endpoint]))


def frame(cell: str, seq: int, **changes: object) -> TrackerFrame:
    base = TrackerFrame(
        cell=cell,
        seq=seq,
        frame_seq=seq,
        stamp=seq * FRAME_PERIOD_S,
        session="s",
        trial=0,
        hand=(0.1, 0.2, 0.3),
    )
    return base.model_copy(update=changes)


def matching(publisher: zenoh.Publisher) -> bool:
    # the stub types ``matching_status`` as bool; at runtime it is a zenoh.MatchingStatus
    return publisher.matching_status.matching  # type: ignore[attr-defined]


class Inbox:
    def __init__(self, n: Node) -> None:
        self.node = n
        self.items: list[tuple[TrackerFrame, Received]] = []

        def keep(m: TrackerFrame, r: Received) -> None:
            self.items.append((m, r))

        n.subscribe(keys.TRACKER_FRAME, keep)

    def wait(self, count: int, what: str = "messages") -> None:
        wait_until(lambda: (self.node.poll(0.01), len(self.items) >= count)[1], 10, what)

    def wait_rejected(self, reason: Rejection, count: int = 1) -> None:
        wait_until(
            lambda: (self.node.poll(0.01), self.node.rejected[reason] >= count)[1], 10, f"{reason} rejection"
        )


def test_two_sessions_exchange_typed_messages(router: str, cell: str) -> None:
    with node("pub", cell, router) as a, node("sub", cell, router) as b:
        inbox = Inbox(b)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "a matching subscriber")
        sent = [frame(cell, k) for k in range(5)]
        for f in sent:
            pub.put(f)
        inbox.wait(5)
        assert [m for m, _ in inbox.items] == sent
        received = inbox.items[0][1]
        assert received.key == f"hri/{cell}/tracker/frame" and received.payload == encode(sent[0])
        assert received.pub_wall is not None and received.recv_wall >= received.pub_wall - 0.01
        assert a.messages_out["tracker/frame"] == 5 and b.messages_in["tracker/frame"] == 5


def test_each_kind_of_bad_input_is_dropped_and_counted(router: str, cell: str) -> None:
    with node("sub", cell, router) as b, open_session("client", [router]) as raw:
        inbox = Inbox(b)
        key = keys.TRACKER_FRAME.key(cell)
        wait_until(lambda: matching(raw.declare_publisher(key)), 5, "subscriber")
        good = frame(cell, 5).model_dump()
        nan = {**good, "hand": [math.nan, 0.0, 0.0]}
        raw.put(key, b"garbage")
        inbox.wait_rejected(Rejection.UNDECODABLE)
        raw.put(key, msgpack.packb([1, 2]))
        inbox.wait_rejected(Rejection.NOT_A_MAP)
        raw.put(key, msgpack.packb(nan))
        inbox.wait_rejected(Rejection.NON_FINITE)
        raw.put(key, msgpack.packb({**good, "hand": "here"}))
        inbox.wait_rejected(Rejection.SCHEMA)
        raw.put(key, encode(frame("othercell", 5)))
        inbox.wait_rejected(Rejection.WRONG_CELL)
        raw.put(key, encode(frame(cell, 5)))
        inbox.wait(1)
        raw.put(key, encode(frame(cell, 5)))
        inbox.wait_rejected(Rejection.DUPLICATE_SEQ)
        raw.put(key, encode(frame(cell, 3)))
        inbox.wait_rejected(Rejection.OUT_OF_ORDER)
        raw.put(key, encode(frame(cell, 6)))
        inbox.wait(2, "the stream to go on after bad input")
        assert [(m.seq, r.restarted) for m, r in inbox.items] == [(5, False), (6, False)]
        status = b.status()
        assert status.rejected == {
            r: 1
            for r in (
                "undecodable",
                "not_a_map",
                "non_finite",
                "schema",
                "wrong_cell",
                "duplicate_seq",
                "out_of_order",
            )
        }
        assert status.rejected_by_key[key]["undecodable"] == 1
        assert status.last_rejection is not None and "seq 3 after 5" in status.last_rejection


def test_a_huge_payload_is_refused_by_size_and_the_stream_goes_on(router: str, cell: str) -> None:
    """A 1M-key map (~11 MB) through a real router is counted ``too_large``; frames go on."""
    with node("sub", cell, router) as b, open_session("client", [router]) as raw:
        inbox = Inbox(b)
        key = keys.TRACKER_FRAME.key(cell)
        wait_until(lambda: matching(raw.declare_publisher(key)), 5, "subscriber")
        raw.put(key, encode(frame(cell, 1)))
        inbox.wait(1)
        # BLOCK: ~180 fragments, which the default (drop) may lose on a loaded machine
        raw.put(
            key,
            msgpack.packb({str(k): k for k in range(1_000_000)}),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        raw.put(key, encode(frame(cell, 2)))
        # both arrive before they are handled, so one poll times the refusal and the frame after it
        wait_until(lambda: b._inbox.qsize() >= 2, 10, "the huge payload and the next frame queued")
        started = time.thread_time()  # its cost: CPU, which another busy process does not add to
        b.poll(0.0)
        handled_s = time.thread_time() - started
        assert [m.seq for m, _ in inbox.items] == [1, 2]
        assert b.rejected == {"too_large": 1}, b.rejected
        assert b.status().last_rejection is not None and "for TrackerFrame (at most 65536)" in str(
            b.status().last_rejection
        )
        assert handled_s < 0.05, handled_s


def test_each_put_names_its_publisher(router: str, cell: str) -> None:
    """Zenoh sends no source info by default; the runtime's publishers attach their entity id."""
    with (
        node("pub", cell, router) as a,
        node("sub", cell, router) as b,
        open_session("client", [router]) as raw,
    ):
        inbox = Inbox(b)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "a matching subscriber")
        pub.put(frame(cell, 0))
        inbox.wait(1)
        time.sleep(0.6)  # once the first publisher is silent, another may take the key over
        raw.put(pub.key, encode(frame(cell, 1)))  # a plain session put: no source info
        inbox.wait(2)
        assert [(r.publisher, r.restarted) for _, r in inbox.items] == [
            (f"{pub.id.zid}/{pub.id.eid}", False),
            (None, True),
        ]
        other = a.publisher(keys.TRACKER_FRAME)  # another publisher of the same session
        assert (other.id.zid, other.id.eid) != (pub.id.zid, pub.id.eid)
        other.undeclare()


def test_a_huge_seq_is_refused_and_the_stream_goes_on(router: str, cell: str) -> None:
    """Issue 13: a valid frame with seq 2^64-1 once blocked its key until the publisher restarted."""
    with (
        node("pub", cell, router) as a,
        node("sub", cell, router) as b,
        open_session("client", [router]) as raw,
    ):
        inbox = Inbox(b)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "a matching subscriber")
        for k in range(5):
            pub.put(frame(cell, k))
        inbox.wait(5)
        huge = encode(frame(cell, 2**64 - 1))
        raw.put(pub.key, huge)  # from another publisher
        raw.put(pub.key, huge, source_info=zenoh.SourceInfo(pub.id, 99))  # claiming the real one's id
        inbox.wait_rejected(Rejection.SEQ_JUMP, 2)
        for k in range(5, 10):
            pub.put(frame(cell, k))
        inbox.wait(10, "the real stream after the jumps")
        assert [m.seq for m, _ in inbox.items] == list(range(10))
        assert b.rejected == {"seq_jump": 2}, b.rejected


def test_a_restart_is_a_new_publisher_not_a_seq_of_zero(router: str, cell: str) -> None:
    with (
        node("pub", cell, router) as a,
        node("sub", cell, router) as b,
        open_session("client", [router]) as raw,
    ):
        inbox = Inbox(b)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "a matching subscriber")
        for k in range(5):
            pub.put(frame(cell, k))
        inbox.wait(5)
        raw.put(pub.key, encode(frame(cell, 0)), source_info=zenoh.SourceInfo(pub.id, 5))  # same id
        inbox.wait_rejected(Rejection.OUT_OF_ORDER, 1)
        with node("pub2", cell, router) as c:  # a restarted process: a new publisher, from 0
            restarted = c.publisher(keys.TRACKER_FRAME)
            wait_until(lambda: matching(restarted._pub), 5, "a matching subscriber")
            restarted.put(frame(cell, 0))  # while the first one is live: it cannot cut in
            inbox.wait_rejected(Rejection.OUT_OF_ORDER, 2)
            time.sleep(0.6)  # the first one silent (seq.TAKEOVER_S = 0.5 s): the key is free
            restarted.put(frame(cell, 0))
            restarted.put(frame(cell, 1))
            inbox.wait(7, "the restarted publisher's frames")
        assert [(m.seq, r.restarted) for m, r in inbox.items][4:] == [(4, False), (0, True), (1, False)]
        assert b.rejected == {"out_of_order": 2}, b.rejected


class _UncopyablePayload:
    """An oversized payload whose bytes fail the test if anything copies them out."""

    def __len__(self) -> int:
        return 11_000_000

    def to_bytes(self) -> bytes:
        raise AssertionError("an oversized payload was copied out of Zenoh before its size was checked")


def test_an_oversized_payload_is_refused_before_it_is_copied(
    router: str, cell: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    with node("sub", cell, router) as b:
        deliveries: list[Callable[[Any, float], None]] = []
        monkeypatch.setattr(b, "_queue_samples", lambda _key, deliver: deliveries.append(deliver))
        Inbox(b)
        sample = SimpleNamespace(
            key_expr=keys.TRACKER_FRAME.key(cell), payload=_UncopyablePayload(), attachment=None
        )
        deliveries[0](sample, time.time())
        assert b.rejected == {"too_large": 1}, b.rejected


def test_status_config_and_liveliness_are_served(router: str, cell: str) -> None:
    with open_session("client", [router]) as observer:
        alive: list[str] = []
        observer.liveliness().declare_subscriber(
            f"hri/{cell}/alive/*",
            lambda s: alive.append(f"{'PUT' if s.kind == zenoh.SampleKind.PUT else 'DELETE'} {s.key_expr}"),
            history=True,
        )
        with node("predictor", cell, router) as n:
            n.announce()
            wait_until(lambda: alive == [f"PUT hri/{cell}/alive/predictor"], 5, "liveliness token")
            [reply] = list(observer.get(keys.status_key(cell, "predictor"), timeout=5))
            assert reply.ok is not None
            status = decode(reply.ok.payload.to_bytes(), ServiceStatus)
            assert status.service == "predictor" and status.cell == cell and status.uptime_s >= 0
            assert str(reply.ok.encoding) == "application/msgpack;ServiceStatus/1"
            [reply] = list(observer.get(keys.config_key(cell, "predictor"), timeout=5))
            assert reply.ok is not None
            config = decode(reply.ok.payload.to_bytes(), ServiceConfig)
            assert config.settings["cell"] == cell and config.settings["connect"] == [router]
        wait_until(
            lambda: alive[-1:] == [f"DELETE hri/{cell}/alive/predictor"], 5, "the token to go on close"
        )


def test_a_wildcard_service_answers_for_every_cell(router: str) -> None:
    with node("recorder", "*", router) as n, open_session("client", [router]) as observer:
        assert n.cell == "*"
        for cell in ("anycell", unique_cell()):
            replies = list(observer.get(keys.status_key(cell, "recorder"), timeout=5))
            assert len(replies) == 1 and replies[0].ok is not None, replies
            reply = replies[0].ok
            assert str(reply.key_expr) == keys.status_key(cell, "recorder")  # on the key asked
            assert str(reply.encoding) == "application/msgpack;ServiceStatus/1"
            status = decode(reply.payload.to_bytes(), ServiceStatus)
            assert (status.service, status.cell) == ("recorder", "*") and status.uptime_s >= 0


def test_unknown_profile_is_named() -> None:
    with pytest.raises(FileNotFoundError, match="no Zenoh profile 'nosuch'"):
        open_session("nosuch")


def test_encoding_is_attached_to_published_samples(router: str, cell: str) -> None:
    with node("pub", cell, router) as a, open_session("client", [router]) as observer:
        got: list[zenoh.Sample] = []
        observer.declare_subscriber(keys.TRACKER_FRAME.key(cell), got.append)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "subscriber")
        pub.put(frame(cell, 0))
        wait_until(lambda: len(got) == 1, 5, "sample")
        assert str(got[0].encoding) == "application/msgpack;TrackerFrame/1"


@pytest.mark.parametrize("profile", ["client", "peer"])
def test_each_profile_connects_through_the_router(endpoint: str, cell: str, profile: str) -> None:
    settings = ServiceSettings(cell=cell, connect=[endpoint], zenoh=profile)
    with (
        open_session("router", listen=[endpoint]) as router,
        Node("pub", settings) as a,
        node("sub", cell, endpoint) as b,
    ):
        # the router sees the node in the mode its profile is named for, and the node sees the router

        def modes() -> dict[str, str]:
            return {str(t.zid): str(t.whatami) for t in router.info.transports()}

        node_zid = str(a.session.info.zid())
        wait_until(lambda: node_zid in modes(), 5, "the router to see the node")
        assert modes()[node_zid] == profile, modes()
        assert [str(z) for z in a.session.info.routers_zid()] == [str(router.info.zid())]
        inbox = Inbox(b)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "a matching subscriber")
        pub.put(frame(cell, 0))
        inbox.wait(1)
        assert [m for m, _ in inbox.items] == [frame(cell, 0)]


def test_a_failing_handler_is_counted_and_the_service_goes_on(router: str, cell: str) -> None:
    with node("pub", cell, router) as a, node("sub", cell, router) as b:
        seen: list[int] = []

        def handler(message: TrackerFrame, _r: Received) -> None:
            if message.seq == 1:
                raise ZeroDivisionError("boom")
            seen.append(message.seq)

        b.subscribe(keys.TRACKER_FRAME, handler)
        pub = a.publisher(keys.TRACKER_FRAME)
        wait_until(lambda: matching(pub._pub), 5, "a matching subscriber")
        for k in range(3):
            pub.put(frame(cell, k))
        wait_until(lambda: (b.poll(0.01), len(seen) == 2)[1], 10, "frames after the failure")
        assert seen == [0, 2] and b.rejected == {"handler_error": 1}
        assert "ZeroDivisionError: boom" in (b.last_rejection or "")


def test_an_answer_is_built_from_its_frames_lineage_and_published(router: str, cell: str) -> None:
    """``answer_with`` publishes what ``build`` makes of the frame's header, on the cell's publisher
    (seq 0, 1, ... per publisher)."""
    with node("predictor", cell, router) as a, node("sub", cell, router) as b:
        got: list[HandPrediction] = []
        b.subscribe(keys.PREDICTOR_HAND, lambda m, _r: got.append(m))
        source = frame(cell, 7)
        received = Received(keys.TRACKER_FRAME.key(cell), cell, recv_wall=100.0, pub_wall=99.5, payload=b"")

        def hand(header: Lineage) -> HandPrediction:
            return HandPrediction(
                **header, model="cv", valid=True, mean=(1, 2, 3), variance=(0, 0, 0),
                window_s=2.0, horizon_s=0.5, fit_ms=0.1,
            )  # fmt: skip

        wait_until(lambda: matching(a.cell_publisher(keys.PREDICTOR_HAND, cell)._pub), 5, "subscriber")
        sent = answer_with(a, keys.PREDICTOR_HAND, source, received, hand)
        answer_with(a, keys.PREDICTOR_HAND, source, received, hand)
        wait_until(lambda: (b.poll(0.01), len(got) == 2)[1], 10, "both answers")
        assert got[0] == sent
        assert (sent.cell, sent.seq, sent.frame_seq, sent.stamp) == (cell, 0, 7, source.stamp)
        assert (sent.frame_wall, sent.recv_wall) == (99.5, 100.0) and sent.pub_wall >= 100.0
        but = {"seq": 0, "pub_wall": 0.0}  # the second: the same fields, the publisher's next seq
        assert got[1].seq == 1 and got[1].model_copy(update=but) == sent.model_copy(update=but)
