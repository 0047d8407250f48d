"""Credentials: generated per installation, owner-only, never tracked; known or exposed ones refused."""

from __future__ import annotations

import json
import re
import stat
import subprocess
from pathlib import Path

import pytest
import zenoh

from schemas import keys
from schemas.ros2 import topics
from services.runtime.credentials import (
    DEV_SWITCH,
    KNOWN_DEV_DIGESTS,
    REPO,
    CredentialsRefused,
    Profile,
    check,
    is_loopback,
)
from services.runtime.session import checked_profile, load_config, open_session
from services.tools import acl
from services.tools.credentials import Layout, read_users, write_credentials

pytestmark = pytest.mark.unit

# the first development password once committed; its digest is what the guard knows
DEV_PASSWORD = "-".join(("dev", "executor", "pw"))


def tracked_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True)
    return [REPO / name for name in listed.stdout.decode().split("\0") if name and (REPO / name).is_file()]


def profile(tmp_path: Path, **fields: object) -> Profile:
    source = tmp_path / "p.json5"
    source.touch(mode=0o600)
    base: dict[str, object] = dict(
        source=source, mode="client", listen=(), connect=("tls/127.0.0.1:7448",), user="executor",
        password="x" * 43, dictionary=None,
    )  # fmt: skip
    return Profile(**{**base, **fields})  # type: ignore[arg-type]


def test_the_generated_credentials_are_owner_only_long_random_and_kept_on_a_rerun(tmp_path: Path) -> None:
    out = tmp_path / "secrets"
    write_credentials(out, Layout(secrets=str(out)))
    users = read_users(out / "users.txt")
    assert set(users) == set(acl.identities(None))
    assert all(len(p) >= 40 for p in users.values()) and len(set(users.values())) == len(users)
    assert stat.S_IMODE(out.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in out.iterdir())
    write_credentials(out, Layout(secrets=str(out)))
    assert read_users(out / "users.txt") == users  # a rerun keeps them
    write_credentials(out, Layout(secrets=str(out)), rotate=True)
    assert not set(read_users(out / "users.txt").values()) & set(users.values())


def test_every_generated_profile_opens_in_zenoh_and_passes_the_guard(tmp_path: Path) -> None:
    out = tmp_path / "secrets"
    write_credentials(out, Layout(secrets=str(out)), cells=["cell0", "cell1"])
    users = read_users(out / "users.txt")
    for path in out.glob("*.json5"):
        config = load_config(path)
        found = checked_profile(config, path)
        assert check(found, env={}) is None, path
        if path.stem != "router":
            assert found.user == path.stem and found.password == users[path.stem]
            assert found.listen == () and found.mode == "client"
    router = checked_profile(load_config(out / "router.json5"), out / "router.json5")
    assert router.dictionary == out / "users.txt" and router.listen == ("tls/127.0.0.1:7448",)


def test_the_acl_has_a_role_for_every_service() -> None:
    assert set(acl.ROLES) == set(keys.SERVICES)


def test_the_acl_names_one_cell_per_identity() -> None:
    control = acl.access_control(["cell0", "cell1"])
    rules = {r["id"]: r for r in control["rules"]}
    for policy in control["policies"]:
        (user,) = policy["subjects"]
        if "@" not in user:
            continue
        cell = user.split("@", 1)[1]
        for rule_id in policy["rules"]:
            # its cell's streams, and the ros2 adapter's its cell's ROS keys (schemas/ros2/topics.py)
            own = (f"hri/{cell}/", f"{topics.ROOT}/{topics.cell_token(cell)}/")
            assert all(k.startswith(own) for k in rules[rule_id]["key_exprs"]), (user, rule_id)
    assert {"selector@cell0", "selector@cell1", "observer", "router"} <= {
        s["id"] for s in control["subjects"]
    }
    with pytest.raises(ValueError, match="not a cell name"):
        acl.access_control(["cell0/**"])


def test_a_known_development_password_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(CredentialsRefused) as refused:
        check(profile(tmp_path, password=DEV_PASSWORD), env={})
    message = str(refused.value)
    assert "known development default" in message and "make credentials" in message and "\n" not in message


def test_the_dev_switch_allows_known_credentials_on_loopback_only(tmp_path: Path) -> None:
    dev = profile(tmp_path, password=DEV_PASSWORD)
    warning = check(dev, env={DEV_SWITCH: "1"})
    assert warning is not None and "loopback" in warning
    remote = profile(tmp_path, password=DEV_PASSWORD, connect=("tls/10.0.0.1:7448",))
    with pytest.raises(CredentialsRefused, match=r"10\.0\.0\.1"):
        check(remote, env={DEV_SWITCH: "1"})


def test_a_short_password_a_file_in_the_checkout_or_one_others_can_read_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CredentialsRefused, match="shorter than"):
        check(profile(tmp_path, password="x" * 7), env={})
    with pytest.raises(CredentialsRefused, match="inside the checkout"):
        check(profile(tmp_path, source=REPO / "deploy" / "zenoh" / "client.json5"), env={})
    readable = tmp_path / "open.json5"
    readable.touch(mode=0o644)
    readable.chmod(0o644)
    with pytest.raises(CredentialsRefused, match="readable by others"):
        check(profile(tmp_path, source=readable), env={})
    users = tmp_path / "users.txt"
    users.write_text(f"executor:{DEV_PASSWORD}\n")
    users.chmod(0o600)
    with pytest.raises(CredentialsRefused, match="known development default"):
        check(profile(tmp_path, mode="router", user=None, password=None, dictionary=users), env={})


def test_a_listener_off_loopback_needs_tls_and_authentication(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("executor:" + "y" * 43 + "\n")
    users.chmod(0o600)
    router = dict(mode="router", user=None, password=None, connect=())
    with pytest.raises(CredentialsRefused, match="off loopback"):
        check(profile(tmp_path, listen=("tcp/0.0.0.0:7447",), **router), env={DEV_SWITCH: "1"})
    with pytest.raises(CredentialsRefused, match="off loopback"):
        check(profile(tmp_path, listen=("tls/0.0.0.0:7448",), **router), env={})  # TLS, no auth
    assert check(profile(tmp_path, listen=("tls/0.0.0.0:7448",), dictionary=users, **router), env={}) is None
    assert check(profile(tmp_path, listen=("tcp/127.0.0.1:7447",), **router), env={}) is None


def test_open_session_refuses_before_opening_anything(tmp_path: Path) -> None:
    path = tmp_path / "dev.json5"
    usrpwd = {"user": "executor", "password": DEV_PASSWORD}
    config = {
        "mode": "client",
        "connect": {"endpoints": ["tls/127.0.0.1:1"]},
        "transport": {"auth": {"usrpwd": usrpwd}},
    }
    path.write_text(json.dumps(config))
    path.chmod(0o600)
    with pytest.raises(CredentialsRefused):
        open_session(path, retry_s=0)
    with pytest.raises(CredentialsRefused, match="off loopback"):
        open_session("router", listen=["tcp/0.0.0.0:0"], retry_s=0)
    with pytest.raises(zenoh.ZError):  # with the switch on loopback it goes on to Zenoh (no router)
        from unittest import mock

        with mock.patch.dict("os.environ", {DEV_SWITCH: "1"}):
            open_session(path, retry_s=0)


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [("tcp/127.0.0.1:7447", True), ("tls/[::1]:7448", True), ("tcp/localhost:1", True),
     ("tcp/[::]:0", False), ("tcp/0.0.0.0:7447", False), ("tls/10.0.0.1:7448", False)],
)  # fmt: skip
def test_is_loopback(endpoint: str, loopback: bool) -> None:
    assert is_loopback(endpoint) is loopback


def test_no_password_is_written_in_a_tracked_file() -> None:
    # a password value in json5/json/toml/env/conf/yaml/python (``password: "..."``, ``password=...``)
    literal = re.compile(r"""password["']?\s*[:=]\s*["'][^"'\s]{4,}["']""", re.IGNORECASE)
    import hashlib

    found = []
    for path in tracked_files():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        found += [f"{path.relative_to(REPO)}: {m.group(0)}" for m in literal.finditer(text)]
        words = set(re.findall(r"[A-Za-z0-9_\-]{8,64}", text))
        found += [f"{path.relative_to(REPO)}: a known dev password" for w in words
                  if hashlib.sha256(w.encode()).hexdigest() in KNOWN_DEV_DIGESTS]  # fmt: skip
    assert found == [], found


def test_no_tracked_template_listens_on_every_interface_without_tls() -> None:
    found = [
        str(path.relative_to(REPO))
        for path in tracked_files()
        if path.suffix in {".json5", ".json", ".toml", ".env", ".conf", ".service", ".md", ""}
        and "tcp/0.0.0.0" in path.read_text(errors="replace")
    ]
    assert found == [], found


def test_generated_profiles_cap_messages_as_the_default_router_does(tmp_path: Path) -> None:
    out = tmp_path / "secrets"
    write_credentials(out, Layout(secrets=str(out)))
    default = load_config("router")
    for name in ("router", "executor", "observer"):
        config = load_config(out / f"{name}.json5")
        for key in ("transport/link/rx/max_message_size", "transport/shared_memory/enabled"):
            assert config.get_json(key) == default.get_json(key), (name, key)
