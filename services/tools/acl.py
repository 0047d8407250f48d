"""Zenoh access-control rules for the secure profile, generated from a deployment's cell list.

Each service is one identity per cell it serves (``executor@cell0``), allowed only its own
streams, token and queryables under ``hri/<cell>/``; with no cell list the identities are plain
service names allowed under ``hri/*/`` (one machine, any cell). ``observer`` reads every cell and
publishes nothing; ``router`` (another site's router) relays everything.

How the router applies a rule: a message is checked on the face it arrives by (flow ``ingress``,
subject = the sender) and on each face it leaves by (``egress``, subject = the receiver), so "X
may publish K" is put/ingress on K for X and "Y receives K" is declare_subscriber/ingress plus
put/egress on K for Y; a put is delivered only when both pass.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from schemas import keys
from schemas.ros2 import topics

OBSERVER = "observer"
ROUTER = "router"
ROS2_BRIDGE = "ros2_bridge"
ALL_CELLS = "*"
CELL_NAME = re.compile(r"[A-Za-z0-9_\-]+")  # as Message.cell


@dataclass(frozen=True)
class Role:
    """What one service publishes and receives (stream suffixes; ``**`` = every stream), and the
    keys outside ``hri/**`` it publishes on (``{cell}``: its cell as a ROS name token)."""

    publishes: tuple[str, ...]
    receives: tuple[str, ...]
    publishes_outside: tuple[str, ...] = ()

    def outside(self, cell: str) -> list[str]:
        return [k.format(cell=topics.cell_token(cell)) for k in self.publishes_outside]


ROLES: dict[str, Role] = {
    "tracker_bridge": Role(
        (keys.TRACKER_FRAME.suffix, keys.TRACKER_TRIAL.suffix), (keys.EXECUTOR_STATE.suffix,)
    ),
    "predictor": Role((keys.PREDICTOR_HAND.suffix,), (keys.TRACKER_FRAME.suffix,)),
    "selector": Role(
        (keys.SELECTOR_TARGET.suffix,),
        (keys.TRACKER_FRAME.suffix, keys.TRACKER_TRIAL.suffix, keys.PREDICTOR_HAND.suffix),  # trial: ORC
    ),
    "executor": Role(
        (keys.EXECUTOR_STATE.suffix, keys.EXECUTOR_EVENT.suffix), (keys.SELECTOR_TARGET.suffix,)
    ),
    "recorder": Role((keys.RECORDER_TRIAL.suffix,), ("**",)),
    # ROS 2 out: every stream in (each becomes a ROS message), CDR out on its cell's ROS keys alone
    "ros2": Role((), tuple(s.suffix for s in keys.STREAMS), (f"{topics.ROOT}/{{cell}}/**",)),
}


def identity(service: str, cell: str) -> str:
    """The username a service uses for ``cell`` (``executor``, or ``executor@cell0``)."""
    return service if cell == ALL_CELLS else f"{service}@{cell}"


def served_cells(cells: Sequence[str] | None) -> list[str]:
    """A deployment's cells, checked (``ValueError``, one line): each a cell name, and no two with
    the same ROS name token (``cell-a`` and ``cell_a``, ``7`` and ``cell_7``: ``topics.cell_token``),
    whose ros2 identities would each be granted the other's ROS keys. None: any cell (``*``)."""
    served = list(cells) if cells else [ALL_CELLS]
    by_token: dict[str, str] = {}
    for cell in served:
        if cell == ALL_CELLS:
            continue
        if not CELL_NAME.fullmatch(cell):
            raise ValueError(f"not a cell name: {cell!r} (letters, digits, _ and -)")
        other = by_token.setdefault(topics.cell_token(cell), cell)
        if other != cell:
            raise ValueError(
                f"cells {other!r} and {cell!r} share the ROS name {topics.cell_token(cell)!r}"
                f" (/{topics.ROOT}/{topics.cell_token(cell)}/...): rename one"
            )
    return served


def identities(cells: Sequence[str] | None) -> list[str]:
    """Every username of a deployment: each service per cell, the observer, the ROS 2 bridge, the
    router (the cells checked: ``served_cells``)."""
    served = served_cells(cells)
    return [identity(s, c) for c in served for s in ROLES] + [OBSERVER, ROS2_BRIDGE, ROUTER]


def _rule(
    rule_id: str, flows: Sequence[str], messages: Sequence[str], key_exprs: Sequence[str]
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": list(key_exprs),
    }


def _service_rules(service: str, cell: str) -> list[dict[str, Any]]:
    role = ROLES[service]
    root = f"{keys.ROOT}/{cell}"
    own = identity(service, cell)
    published = [f"{root}/{s}" for s in role.publishes] + role.outside(cell)
    return [
        # watch liveliness; see where subscribers and queryables are (routes its puts and queries)
        _rule(
            f"{own}/liveliness-watch",
            ["ingress", "egress"],
            ["declare_liveliness_subscriber", "liveliness_query"],
            [f"{root}/alive/*"],
        ),
        _rule(f"{own}/liveliness-see", ["egress"], ["liveliness_token"], [f"{root}/alive/*"]),
        _rule(
            f"{own}/see-declarations",
            ["egress"],
            ["declare_subscriber", "declare_queryable"],
            [f"{root}/**", *role.outside(cell)],
        ),
        # its own token and config/status queryables: declaring, replying, being sent the queries
        _rule(f"{own}/token", ["ingress"], ["liveliness_token"], [keys.liveliness(cell, service)]),
        _rule(
            f"{own}/serve",
            ["ingress"],
            ["declare_queryable", "reply"],
            [keys.config_key(cell, service), keys.status_key(cell, service)],
        ),
        _rule(
            f"{own}/be-queried",
            ["egress"],
            ["query"],
            [keys.config_key(cell, service), keys.status_key(cell, service)],
        ),
        _rule(f"{own}/publish", ["ingress"], ["put", "delete"], published),
        _rule(
            f"{own}/subscribe", ["ingress"], ["declare_subscriber"], [f"{root}/{s}" for s in role.receives]
        ),
        _rule(f"{own}/receive", ["egress"], ["put", "delete"], [f"{root}/{s}" for s in role.receives]),
    ]


def _observer_rules() -> list[dict[str, Any]]:
    every = [f"{keys.ROOT}/**"]
    return [
        _rule(
            f"{OBSERVER}/liveliness",
            ["ingress", "egress"],
            ["declare_liveliness_subscriber", "liveliness_query"],
            [f"{keys.ROOT}/*/alive/*"],
        ),
        _rule(f"{OBSERVER}/liveliness-see", ["egress"], ["liveliness_token"], [f"{keys.ROOT}/*/alive/*"]),
        _rule(f"{OBSERVER}/see-declarations", ["egress"], ["declare_subscriber", "declare_queryable"], every),
        _rule(f"{OBSERVER}/subscribe", ["ingress"], ["declare_subscriber"], every),
        _rule(f"{OBSERVER}/receive", ["egress"], ["put", "delete"], every),
        _rule(f"{OBSERVER}/query", ["ingress"], ["query"], every),
        _rule(f"{OBSERVER}/replies", ["egress"], ["reply"], every),
    ]


def _ros2_bridge_rules() -> list[dict[str, Any]]:
    """zenoh-bridge-ros2dds: it subscribes to a ROS key when a ROS node reads that topic, and gets
    what the ros2 adapters publish there, every cell's; it publishes nothing and sees nothing of
    ``hri/**`` (its own liveliness tokens and queries, for other bridges, are refused: unused here)."""
    ros = [f"{topics.ROOT}/**"]
    return [
        _rule(f"{ROS2_BRIDGE}/subscribe", ["ingress"], ["declare_subscriber"], ros),
        _rule(f"{ROS2_BRIDGE}/receive", ["egress"], ["put", "delete"], ros),
    ]


def _router_rules() -> list[dict[str, Any]]:
    """Another router relays for its own clients: every message, both ways, under hri/**."""
    messages = [
        "put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
        "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
    ]  # fmt: skip
    return [_rule(f"{ROUTER}/relay", ["ingress", "egress"], messages, [f"{keys.ROOT}/**"])]


def access_control(cells: Sequence[str] | None = None) -> dict[str, Any]:
    """The ``access_control`` block of the router's config: default deny, one subject per identity."""
    served = served_cells(cells)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def grant(user: str, granted: list[dict[str, Any]]) -> None:
        rules.extend(granted)
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"subjects": [user], "rules": [r["id"] for r in granted]})

    for cell in served:
        for service in ROLES:
            grant(identity(service, cell), _service_rules(service, cell))
    grant(OBSERVER, _observer_rules())
    grant(ROS2_BRIDGE, _ros2_bridge_rules())
    grant(ROUTER, _router_rules())
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
