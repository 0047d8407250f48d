"""The secure profile with real processes: TLS, user/password, access control.

One router and pipeline for the module, on a free TLS port. The certificates are made by
deploy/secure/make-certs.sh and the credentials by `hapticflow secure credentials`'s code into a
temporary folder, with absolute paths, as an installation makes its own; so this needs neither
`make certs` nor `make credentials` nor a particular working directory.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from schemas import keys
from schemas.codec import decode, encode, encoding_for
from schemas.messages import RobotState, ServiceStatus, TargetDecision
from schemas.ros2 import topics
from services.dataio.samples import TrackerSample
from services.dataio.sessions import SESSIONS_DIR, TrialRecord, load_session, write_session
from services.runtime.session import load_config, open_session
from services.stack import HAPTICFLOW, REPO, Stack, free_endpoint
from services.tools.acl import ROLES
from services.tools.credentials import Layout, read_users, write_credentials
from tests.conftest import unique_cell, wait_until
from tests.rerun_check import column, ns

pytestmark = [
    pytest.mark.xdist_group("secure"),  # one worker starts the module's secure stack, once
    pytest.mark.security,
    pytest.mark.skipif(
        shutil.which("openssl") is None, reason="openssl is needed to make the dev certificates"
    ),
]

SECURE = REPO / "deploy" / "secure"
ZENOH_CLI = str(Path(sys.executable).with_name("zenoh"))
REAL_SESSION = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"
TRIAL_FRAMES = 102


def short_session(path: Path) -> Path:
    """Two 3 s trials cut from a real session."""
    frames = load_session(REAL_SESSION).frames
    trials = []
    for start, (a, b) in ((0, (2, 11)), (400, (5, 18))):
        chunk = frames[start : start + TRIAL_FRAMES]
        trials.append(TrialRecord([TrackerSample(t=f.stamp, hand=f.hand) for f in chunk], a, b, "test"))
    return write_session(path, "short", trials)


class SecureStack:
    def __init__(self, procs: Stack, profiles: Path, endpoint: str, recording: Path) -> None:
        self.procs, self.profiles, self.endpoint, self.recording = procs, profiles, endpoint, recording

    def profile(self, identity: str) -> Path:
        return self.profiles / f"{identity}.json5"

    def session(self, identity: str) -> zenoh.Session:
        return open_session(self.profile(identity), [self.endpoint], retry_s=10)

    def start(self, name: str, service: str, *args: str) -> None:
        self.procs.start(name, service, "--zenoh", str(self.profile(service)), *args)


def secure_profiles(tmp: Path, endpoint: str, cells: list[str] | None = None) -> Path:
    """Certificates in ``tmp/certs``, this run's passwords and profiles in ``tmp/secrets``."""
    certs = tmp / "certs"
    made = subprocess.run(
        [str(SECURE / "make-certs.sh"), str(certs)], capture_output=True, text=True, timeout=60
    )
    assert made.returncode == 0, made.stderr
    secrets = tmp / "secrets"
    layout = Layout(certs=str(certs), secrets=str(secrets), connect=endpoint, listen=endpoint)
    write_credentials(secrets, layout, cells)
    return secrets


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureStack]:
    tmp = tmp_path_factory.mktemp("secure")
    endpoint = free_endpoint().replace("tcp/", "tls/")
    profiles = secure_profiles(tmp, endpoint)
    with Stack(tmp / "logs") as procs:
        s = SecureStack(procs, profiles, endpoint, tmp / "run.mcap")
        s.start("router", "router", "--listen", endpoint)
        for service in ("predictor", "selector"):
            s.start(service, service, "--connect", endpoint)
        # the executor serves every cell, so the forged/genuine targets of unique cells reach it
        s.start("executor", "executor", "--connect", endpoint, "--cell", "*")
        s.start("recorder", "recorder", "--connect", endpoint, "--out-file", str(s.recording))
        with s.session("observer") as observer:
            alive: set[str] = set()
            observer.liveliness().declare_subscriber(
                "hri/*/alive/*",
                lambda sample: alive.add(str(sample.key_expr).rsplit("/", 1)[-1]),
                history=True,
            )
            wait_until(
                lambda: {"predictor", "selector", "executor", "recorder"} <= alive,
                60,
                f"services alive ({alive})",
            )
        yield s


def target(cell: str, seq: int) -> TargetDecision:
    now = time.time()
    return TargetDecision(
        cell=cell,
        seq=seq,
        stamp=seq / 34,
        frame_seq=seq,
        frame_wall=now,
        recv_wall=now,
        pub_wall=now,
        strategy="test",
        point=11,
        kind="interaction",
        rule="nn",
        hand_used=(0.0, 0.0, 0.0),
    )


def put_target(session: zenoh.Session, message: TargetDecision) -> None:
    session.put(
        keys.SELECTOR_TARGET.key(message.cell),
        encode(message),
        encoding=zenoh.Encoding(encoding_for(TargetDecision)),
    )


class Watch:
    """An observer session's samples, by key."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes]] = []
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def on(self, key: str) -> list[bytes]:
        with self.lock:
            return [payload for k, payload in self.samples if k == key]


def executor_status(observer: zenoh.Session, cell: str) -> ServiceStatus:
    replies = [r.ok for r in observer.get(keys.status_key(cell, "executor"), timeout=5) if r.ok is not None]
    assert len(replies) == 1, replies
    return decode(replies[0].payload.to_bytes(), ServiceStatus)


def test_a_session_without_or_with_wrong_credentials_is_refused(stack: SecureStack) -> None:
    with stack.session("observer"):  # the router is up and takes a valid identity
        pass
    # the observer's profile less its credentials: TLS to the right CA, but no user/password
    anonymous = load_config("client", [stack.endpoint])
    ca = load_config(stack.profile("observer")).get_json("transport/link/tls/root_ca_certificate")
    anonymous.insert_json5("transport/link/tls/root_ca_certificate", ca)
    with pytest.raises(zenoh.ZError):
        zenoh.open(anonymous)
    wrong = load_config(stack.profile("selector"), [stack.endpoint])
    wrong.insert_json5("transport/auth/usrpwd/password", json.dumps(secrets.token_urlsafe(32)))
    with pytest.raises(zenoh.ZError):
        zenoh.open(wrong)
    plain = load_config("client", [stack.endpoint.replace("tls/", "tcp/")])
    with pytest.raises(zenoh.ZError):  # plain TCP to the TLS port: no session either
        zenoh.open(plain)


def test_only_the_selector_identity_can_command_the_executor(stack: SecureStack) -> None:
    forged_cell, genuine_cell = unique_cell(), unique_cell()
    with (
        stack.session("observer") as observer,
        stack.session("predictor") as predictor,
        stack.session("selector") as selector,
    ):
        watch = Watch(observer, "hri/**")
        before = executor_status(observer, forged_cell)
        seq = 0

        def genuine_states() -> int:
            """A well-formed target from an authenticated identity that is not the selector's,
            then the same from the selector's, which does move the robot (a state per target)."""
            nonlocal seq
            put_target(predictor, target(forged_cell, seq))
            put_target(selector, target(genuine_cell, seq))
            seq += 1
            return len(watch.on(keys.EXECUTOR_STATE.key(genuine_cell)))

        wait_until(lambda: genuine_states() >= 3, 30, "robot states for the selector's targets", interval=0.1)

        def genuine_targets_in() -> int:
            status = executor_status(observer, forged_cell).messages_in
            return status.get("selector/target", 0) - before.messages_in.get("selector/target", 0)

        wait_until(lambda: genuine_targets_in() >= seq, 10, "the executor to count every target sent")
        wait_until(lambda: len(watch.on(keys.SELECTOR_TARGET.key(genuine_cell))) >= seq, 10, "the targets")
        after = executor_status(observer, forged_cell)
        assert watch.on(keys.SELECTOR_TARGET.key(forged_cell)) == []  # dropped at the router
        assert watch.on(keys.EXECUTOR_STATE.key(forged_cell)) == []
        assert len(watch.on(keys.SELECTOR_TARGET.key(genuine_cell))) == seq
        got = after.messages_in.get("selector/target", 0) - before.messages_in.get("selector/target", 0)
        assert got == seq, (before.messages_in, after.messages_in)  # the forged ones never arrived
        assert after.rejected == before.rejected


def test_the_observer_sees_everything_and_publishes_nothing(stack: SecureStack) -> None:
    cell = unique_cell()
    with (
        stack.session("observer") as observer,
        stack.session("observer") as witness,
        stack.session("selector") as selector,
    ):
        watch = Watch(witness, "hri/**")
        for seq in range(5):
            put_target(observer, target(cell, seq))
            observer.put(f"hri/{cell}/tracker/frame", b"from the observer")
            observer.put(f"hri/{cell}/executor/state", b"from the observer")
            time.sleep(0.05)  # paced: forged messages spread over time, as an intruder would send them
        seq = 100

        def seen() -> bool:
            nonlocal seq
            put_target(selector, target(cell, seq))
            seq += 1
            return bool(watch.on(keys.EXECUTOR_STATE.key(cell)))

        wait_until(seen, 30, "the observer to see the executor's state", interval=0.1)
        # the state for the last target put, which went out after every forged message: one the
        # router let through would have come before it
        last = seq - 1

        def answered() -> set[int]:
            return {decode(p, RobotState).frame_seq for p in watch.on(keys.EXECUTOR_STATE.key(cell))}

        wait_until(lambda: last in answered(), 10, "the executor's state for the last target")
        # everything it saw came from the services: the targets it put never got out
        assert all(decode(p, TargetDecision).seq >= 100 for p in watch.on(keys.SELECTOR_TARGET.key(cell)))
        assert watch.on(f"hri/{cell}/tracker/frame") == []
        assert all(decode(p, RobotState).frame_seq >= 100 for p in watch.on(keys.EXECUTOR_STATE.key(cell)))
        # it may query every service's status; liveliness of all of them is visible
        assert executor_status(observer, cell).service == "executor"
        tokens = {str(r.ok.key_expr) for r in observer.liveliness().get("hri/*/alive/*", timeout=5) if r.ok}
        assert {"hri/cell0/alive/predictor", "hri/cell0/alive/selector"} <= tokens, tokens


def test_the_live_view_follows_with_the_observers_identity(stack: SecureStack, tmp_path: Path) -> None:
    cell, saved, log_path = unique_cell(), tmp_path / "view.rrd", tmp_path / "view.log"
    with open(log_path, "wb") as log:
        view = subprocess.Popen(
            [*HAPTICFLOW, "view", "--zenoh", str(stack.profile("observer")), "--connect", stack.endpoint,
             "--save", str(saved)],
            cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
    try:
        wait_until(lambda: "following" in log_path.read_text(), 60, "the view subscribed")
        with stack.session("selector") as selector, stack.session("observer") as witness:
            watch = Watch(witness, keys.EXECUTOR_STATE.key(cell))
            for seq in range(5):
                put_target(selector, target(cell, seq))
                time.sleep(0.05)
            wait_until(lambda: len(watch.on(keys.EXECUTOR_STATE.key(cell))) >= 5, 30, "the executor's states")
    finally:
        view.send_signal(signal.SIGTERM)
        try:
            assert view.wait(30) == 0, log_path.read_text()[-3000:]
        finally:
            view.kill()  # (gone already unless it hung)
    states = [decode(p, RobotState) for p in watch.on(keys.EXECUTOR_STATE.key(cell))]
    joints = column(saved, f"/cells/{cell}/series/joints", "Scalars:scalars")
    assert [t for t, _ in joints] == sorted(ns(st.stamp) for st in states)
    assert len(column(saved, f"/cells/{cell}/target", "Points3D:positions")) == 5


def test_a_short_session_replays_end_to_end_through_the_secure_profile(
    stack: SecureStack, tmp_path: Path
) -> None:
    session = short_session(tmp_path / "short.mcap")
    n_frames = 2 * TRIAL_FRAMES
    watch_log = open(tmp_path / "watch.log", "w")
    # the zenoh CLI with the observer's profile, as a person would watch the stack
    cli = [
        ZENOH_CLI,
        "--mode",
        "client",
        "--config",
        str(stack.profile("observer")),
        "--connect",
        stack.endpoint,
    ]
    watcher = subprocess.Popen(
        [*cli, "subscribe", "-k", "hri/cell0/executor/**", "--decoder", "hapticflow"],
        stdout=watch_log,
        stderr=subprocess.STDOUT,
        cwd=REPO,
    )
    try:
        with stack.session("observer") as observer:
            watch = Watch(observer, "hri/cell0/**")
            # a query answered on the same link after the subscriber's declaration: the router has
            # taken the declaration (in order), so the watch gets the replay from its first state
            executor_status(observer, "cell0")
            stack.start(
                "bridge", "tracker_bridge", "--connect", stack.endpoint, "--pacing", "acked",
                "--sessions", str(session),
            )  # fmt: skip
            assert stack.procs.procs["bridge"].wait(60) == 0, stack.procs.log("bridge")
            state_key = keys.EXECUTOR_STATE.key("cell0")
            wait_until(lambda: len(watch.on(state_key)) >= n_frames, 10, "a robot state per frame")
            lineage = sorted(decode(p, RobotState).frame_seq for p in watch.on(state_key))
            assert lineage == list(range(n_frames))
            wait_until(
                lambda: len(watch.on(keys.RECORDER_TRIAL.key("cell0"))) == 2,
                30,
                "the recorder's trial summaries",
            )

            def trial_lines() -> list[str]:
                log = stack.procs.log("recorder").splitlines()
                return [line for line in log if "] " in line and " trial " in line]

            wait_until(lambda: len(trial_lines()) == 2, 10, "the recorder's live line per trial")

            def cli_saw_states() -> bool:
                return "executor/state" in (tmp_path / "watch.log").read_text()

            if not cli_saw_states():  # the CLI (Python, TLS) subscribed after the replay: once more
                stack.start(
                    "bridge2", "tracker_bridge", "--connect", stack.endpoint, "--pacing", "acked",
                    "--sessions", str(session),
                )  # fmt: skip
                assert stack.procs.procs["bridge2"].wait(60) == 0, stack.procs.log("bridge2")
            wait_until(cli_saw_states, 10, "the CLI's lines")
    finally:
        watcher.terminate()
        watcher.wait(10)
        watch_log.close()
    lines = [
        json.loads(line) for line in (tmp_path / "watch.log").read_text().splitlines() if line.startswith("{")
    ]
    assert any(line["key"] == "hri/cell0/executor/state" and "message" in line for line in lines)


def test_a_valid_user_with_another_users_password_is_refused(stack: SecureStack) -> None:
    passwords = read_users(stack.profiles / "users.txt")
    for user, other in (("selector", "executor"), ("observer", "predictor"), ("executor", "observer")):
        config = load_config(stack.profile(user), [stack.endpoint])
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(passwords[other]))
        with pytest.raises(zenoh.ZError):
            zenoh.open(config)


# every form of key an intruder may put on: concrete, wildcard cell, wildcard stream, everything
FORGED_FORMS = ("hri/{cell}/{suffix}", "hri/*/{suffix}", "hri/{cell}/*/*", "hri/{cell}/**", "hri/**", "**")


def test_no_identity_publishes_announces_or_answers_outside_its_role(stack: SecureStack) -> None:
    """Each identity puts on every stream in every key form, declares every service's token and a
    queryable on every service's status: only what its role allows reaches anyone."""
    cell = unique_cell()
    suffixes = [s.suffix for s in keys.STREAMS]
    with stack.session("observer") as witness:
        seen = Watch(witness, "hri/**")
        executor_status(witness, cell)  # answered after the declaration: the router has it
        allowed: set[tuple[str, bytes]] = set()
        for identity in ("tracker_bridge", "predictor", "selector", "executor", "recorder", "observer"):
            with stack.session(identity) as intruder:
                own = set(ROLES[identity].publishes) if identity in ROLES else set()
                for suffix in suffixes:
                    for form in FORGED_FORMS:
                        key = form.format(cell=cell, suffix=suffix)
                        payload = f"forged by {identity} on {key}".encode()
                        intruder.put(key, payload)
                        # its own stream, in this cell or (any-cell identities) with the cell a wildcard
                        if key in (f"hri/{cell}/{suffix}", f"hri/*/{suffix}") and suffix in own:
                            allowed.add((key, payload))
                declared: list[Any] = [
                    intruder.liveliness().declare_token(keys.liveliness(cell, s)) for s in keys.SERVICES
                ]
                queryables = [
                    intruder.declare_queryable(
                        keys.status_key(cell, s), lambda q: q.reply(q.key_expr, b"forged status")
                    )
                    for s in keys.SERVICES
                ]
                time.sleep(0.3)  # the declarations reach the router (or are refused there)
                alive = {
                    str(r.ok.key_expr)
                    for r in witness.liveliness().get(f"hri/{cell}/alive/*", timeout=1)
                    if r.ok
                }
                # its own token only (the stack's executor and recorder serve every cell: hri/*/alive/...)
                own_token = {keys.liveliness(cell, identity)} if identity in ROLES else set()
                assert {t for t in alive if not t.startswith("hri/*/")} == own_token, (identity, alive)
                for service in keys.SERVICES:
                    replies = [
                        r.ok
                        for r in witness.get(
                            keys.status_key(cell, service),
                            timeout=1,
                            target=zenoh.QueryTarget.ALL,
                            consolidation=zenoh.ConsolidationMode.NONE,
                        )
                        if r.ok
                    ]
                    forged = [r for r in replies if r.payload.to_bytes() == b"forged status"]
                    own_status = identity == service
                    assert bool(forged) is own_status, (identity, service, len(forged))
                for entity in [*declared, *queryables]:
                    entity.undeclare()
        time.sleep(0.5)
        with seen.lock:
            got = {(k, p) for k, p in seen.samples if p.startswith(b"forged by")}
        assert got == allowed, sorted(got ^ allowed)[:10]
        print(f"{len(allowed)} forged puts delivered (each identity's own streams), "
              f"{6 * len(suffixes) * len(FORGED_FORMS) - len(allowed)} refused")  # fmt: skip


def test_per_cell_identities_act_on_their_own_cell_only(tmp_path: Path) -> None:
    """A router whose access control is generated for two cells: the selector of one cannot put
    a target into the other, nor receive the other's frames."""
    endpoint = free_endpoint().replace("tcp/", "tls/")
    secrets = secure_profiles(tmp_path, endpoint, cells=["cellA", "cellB"])
    with Stack(tmp_path / "logs") as procs:
        procs.start("router", "router", "--zenoh", str(secrets / "router.json5"))

        def session(identity: str) -> zenoh.Session:
            return open_session(secrets / f"{identity}.json5", [endpoint], retry_s=10)

        with (
            session("observer") as witness,
            session("selector@cellA") as selector,
            session("executor@cellB") as executor_b,
            session("tracker_bridge@cellB") as bridge_b,
        ):
            seen = Watch(witness, "hri/**")
            frames_at_a_selector: list[str] = []
            selector.declare_subscriber(
                "hri/*/tracker/frame", lambda s: frames_at_a_selector.append(str(s.key_expr))
            )
            targets_at_b: list[str] = []
            executor_b.declare_subscriber(
                "hri/*/selector/target", lambda s: targets_at_b.append(str(s.key_expr))
            )
            time.sleep(0.3)

            def sent() -> bool:
                put_target(selector, target("cellA", 0))
                put_target(selector, target("cellB", 0))
                bridge_b.put("hri/cellB/tracker/frame", b"frame of B")
                return bool(seen.on("hri/cellA/selector/target")) and bool(seen.on("hri/cellB/tracker/frame"))

            wait_until(sent, 20, "the genuine messages", interval=0.2)
            time.sleep(0.3)
            assert seen.on("hri/cellB/selector/target") == []  # cell A's selector into cell B: refused
            assert targets_at_b == []  # nor did cell B's executor get it
            assert frames_at_a_selector == []  # cell B's frames do not reach cell A's selector


def serve(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*HAPTICFLOW, "serve", *args],
        capture_output=True, text=True, timeout=60, cwd=REPO, env={**os.environ, **(env or {})},
    )  # fmt: skip


def test_a_service_refuses_development_credentials_and_open_listeners_in_one_line(tmp_path: Path) -> None:
    endpoint = free_endpoint().replace("tcp/", "tls/")
    secrets = secure_profiles(tmp_path, endpoint)
    dev = tmp_path / "dev-predictor.json5"
    text = (secrets / "predictor.json5").read_text()
    password = read_users(secrets / "users.txt")["predictor"]
    dev.write_text(text.replace(password, "-".join(("dev", "predictor", "pw"))))  # the one once committed
    dev.chmod(0o600)
    refused = serve("predictor", "--zenoh", str(dev), "--connect", endpoint)
    assert refused.returncode == 2, refused.stderr[-2000:]
    lines = refused.stderr.strip().splitlines()  # the settings it logged, then the one line, no traceback
    assert "known development default" in lines[-1] and "Traceback" not in refused.stderr, lines
    # the development switch does not let it off loopback
    remote = serve(
        "predictor", "--zenoh", str(dev), "--connect", "tls/192.0.2.1:7448", env={"HF_DEV_CREDENTIALS": "1"}
    )
    assert remote.returncode == 2 and "loopback only" in remote.stderr, remote.stderr[-2000:]
    # a router listening on every interface without TLS and authentication
    port = free_endpoint().rsplit(":", 1)[1]
    router = serve("router", "--listen", f"tcp/0.0.0.0:{port}")
    assert router.returncode == 2 and "off loopback" in router.stderr, router.stderr[-2000:]


def test_the_status_command_works_with_the_observer_identity(stack: SecureStack) -> None:
    done = subprocess.run(
        [*HAPTICFLOW, "status", "--zenoh", str(stack.profile("observer")),
         "--connect", stack.endpoint, "--cell", "cell0", "--service", "predictor"],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    replies = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert [r["message"]["service"] for r in replies] == ["predictor"], done.stdout


def test_the_ros2_identity_publishes_on_its_ros_keys_only(tmp_path: Path) -> None:
    """The ros2 adapter's identity (a router's generated access control) reads the streams and
    announces itself, puts on its ROS keys, which the ROS 2 bridge's identity receives, and on no
    stream of hri/** in any form of key; the bridge's identity puts nowhere."""
    endpoint = free_endpoint().replace("tcp/", "tls/")
    secrets = secure_profiles(tmp_path, endpoint)
    cell = unique_cell()
    ros_key = f"{topics.ROOT}/{cell}/{topics.JOINT_STATES}"
    with Stack(tmp_path / "logs") as procs:
        procs.start("router", "router", "--zenoh", str(secrets / "router.json5"))

        def session(identity: str) -> zenoh.Session:
            return open_session(secrets / f"{identity}.json5", [endpoint], retry_s=10)

        with (
            session("observer") as witness,
            session("ros2_bridge") as bridge,
            session("ros2_bridge") as bridge_witness,
            session("ros2") as ros2,
            session("tracker_bridge") as tracker,
        ):
            seen = Watch(witness, "hri/**")
            ros_seen = Watch(bridge_witness, f"{topics.ROOT}/**")
            frames_at_ros2 = Watch(ros2, keys.TRACKER_FRAME.key(cell))
            token = ros2.liveliness().declare_token(keys.liveliness(cell, "ros2"))
            time.sleep(0.3)
            for suffix in [s.suffix for s in keys.STREAMS]:
                for form in FORGED_FORMS:
                    ros2.put(form.format(cell=cell, suffix=suffix), b"forged by ros2")
            bridge.put(keys.TRACKER_FRAME.key(cell), b"forged by ros2_bridge")
            bridge.put(ros_key, b"forged by ros2_bridge")

            def delivered() -> bool:
                ros2.put(ros_key, b"cdr")
                tracker.put(keys.TRACKER_FRAME.key(cell), b"frame")
                frame = keys.TRACKER_FRAME.key(cell)
                return bool(ros_seen.on(ros_key)) and bool(frames_at_ros2.on(frame)) and bool(seen.on(frame))

            wait_until(
                delivered,
                20,
                "the ROS key at the bridge, a frame at the adapter and the observer",
                interval=0.2,
            )
            alive = {
                str(r.ok.key_expr) for r in witness.liveliness().get(f"hri/{cell}/alive/*", timeout=1) if r.ok
            }
            time.sleep(0.3)
            token.undeclare()
        with seen.lock:
            forged = [(k, p) for k, p in seen.samples if p.startswith(b"forged")]
        assert forged == [], forged[:5]  # nothing forged reached an observer of everything
        assert set(ros_seen.on(ros_key)) == {b"cdr"}  # the bridge's own put on a ROS key went nowhere
        assert alive == {keys.liveliness(cell, "ros2")}
