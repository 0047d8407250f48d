"""Every string and collection of every model is bounded (issue 13), the codec's per-container
caps admit whatever the fields allow, and a value over its field's bound is a ``schema`` error
that names the field and shows a preview of the value."""

from __future__ import annotations

import glob
from typing import Any

import msgpack
import pytest
from pydantic import BaseModel

from schemas.codec import DecodeError, decode, encode, limits
from schemas.messages import (
    MAX_ID_LEN,
    PRINTABLE,
    REPLY_MODELS,
    STREAM_MODELS,
    ExecutorEvent,
    HandPrediction,
    Message,
    RobotState,
    ServiceStatus,
    TrackerFrame,
    TrialInfo,
    TrialSummary,
)
from services.dataio.sessions import SESSIONS_DIR, load_session
from tests.unit.test_codec import EXAMPLES

pytestmark = pytest.mark.unit
MODELS: tuple[type[BaseModel], ...] = (*STREAM_MODELS, *REPLY_MODELS)
WIDE = "\U0001d11e"  # 𝄞: 4 bytes in UTF-8, the worst case of a character


def _resolve(node: dict[str, Any], defs: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in node:
        node = defs[node["$ref"].rsplit("/", 1)[1]]
    return node


def _nodes(schema: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """Every (path, subschema) of a model's JSON Schema, references followed."""
    defs = schema.get("$defs", {})
    out: list[tuple[str, dict[str, Any]]] = []

    def walk(node: dict[str, Any], path: str, seen: frozenset[str]) -> None:
        if "$ref" in node:
            name = node["$ref"].rsplit("/", 1)[1]
            if name in seen:
                return
            seen |= {name}
        node = _resolve(node, defs)
        out.append((path, node))
        for key, child in node.get("properties", {}).items():
            walk(child, f"{path}.{key}", seen)
        for branch in node.get("anyOf", []):
            walk(branch, path, seen)
        for i, item in enumerate(node.get("prefixItems", [])):
            walk(item, f"{path}[{i}]", seen)
        for key in ("items", "additionalProperties", "propertyNames"):
            if isinstance(node.get(key), dict):
                walk(node[key], f"{path}<{key}>", seen)

    walk(schema, schema["title"], frozenset())
    return out


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_every_string_and_collection_is_bounded(model: type[BaseModel]) -> None:
    unbounded = []
    for path, node in _nodes(model.model_json_schema()):
        kind = node.get("type")
        if kind == "string" and "maxLength" not in node and "enum" not in node and "const" not in node:
            unbounded.append(path)
        elif kind == "array" and "maxItems" not in node:
            unbounded.append(path)
        elif (
            kind == "object" and node.get("additionalProperties") is not False and "maxProperties" not in node
        ):
            unbounded.append(path)
    assert unbounded == [], unbounded


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_the_codecs_caps_admit_what_the_fields_allow(model: type[BaseModel]) -> None:
    """No value a field allows is refused ``too_large`` by msgpack's caps before the field's own
    bound names it: every bound is under the model's per-container cap."""
    caps = limits(model)
    nodes = [node for _, node in _nodes(model.model_json_schema())]
    longest = max(n.get("maxLength", 0) for n in nodes)
    assert max(n.get("maxItems", 0) for n in nodes) <= caps.max_array_len
    assert max(n.get("maxProperties", len(n.get("properties", {}))) for n in nodes) <= caps.max_map_len
    assert longest <= caps.max_str_len  # in ASCII; a stream message's in any UTF-8
    if issubclass(model, Message) and model is not TrialSummary:
        assert 4 * longest <= caps.max_str_len


def _largest(node: dict[str, Any], defs: dict[str, Any], key: str = "") -> Any:
    """The largest value a subschema allows (strings of 4-byte characters where no pattern says
    otherwise, every collection at its bound, the widest branch of a union)."""
    node = _resolve(node, defs)
    if "const" in node:
        return node["const"]
    if "enum" in node:
        return max(node["enum"], key=lambda v: len(str(v)))
    if "anyOf" in node:
        branches = [b for b in node["anyOf"] if b.get("type") != "null"]
        return _largest(branches[0], defs, key)
    kind = node.get("type")
    if kind == "object" and {"points", "probabilities", "not_reaching"} <= set(node.get("properties", {})):
        n = node["properties"]["points"]["maxItems"]  # a goal belief: a distribution at its bound
        rest = {k: _largest(v, defs, k) for k, v in node["properties"].items()}
        return {
            **rest,
            "points": [2**63 - 1] * n,
            "probabilities": [1 / (n + 1)] * n,
            "not_reaching": 1 / (n + 1),
        }
    if kind == "object" and "properties" in node:
        return {k: _largest(v, defs, k) for k, v in node["properties"].items()}
    if kind == "object":
        size = node["maxProperties"]
        width = node.get("propertyNames", {}).get("maxLength", 8)
        value = node["additionalProperties"]
        return {f"{i:06d}" + WIDE * (width - 6): _largest(value, defs) for i in range(size)}
    if kind == "array" and "prefixItems" in node:
        return [_largest(item, defs) for item in node["prefixItems"]]
    if kind == "array":
        return [_largest(node["items"], defs) for _ in range(node["maxItems"])]
    if kind == "string":
        pattern = node.get("pattern")
        return (WIDE if pattern in (None, PRINTABLE) else "a") * node["maxLength"]
    if kind == "integer":
        return 2**63 - 1
    if kind == "number":
        return -1.7976931348623157e308
    if kind == "boolean":
        return True
    raise AssertionError(f"no largest value for {key}: {node}")


@pytest.mark.parametrize(
    "model", [m for m in STREAM_MODELS if m is not TrialSummary], ids=lambda m: m.__name__
)
def test_the_largest_legal_stream_message_fits_its_byte_cap(model: type[Message]) -> None:
    """A stream message at every bound at once still fits its 64 KiB: whatever validates is never
    refused by its size. (A summary's timeline and segments at their bounds would not fit its 16
    MiB: there the byte cap binds first, as it must for a trial over an hour long.)"""
    schema = model.model_json_schema()
    message = model.model_validate(_largest(schema, schema.get("$defs", {})))
    payload = encode(message)
    assert len(payload) <= limits(model).max_bytes, (model.__name__, len(payload))
    assert decode(payload, model) == message


def test_the_bundled_sessions_are_within_the_bounds() -> None:
    paths = sorted(glob.glob(str(SESSIONS_DIR / "**" / "*.mcap"), recursive=True))
    assert len(paths) >= 5
    for path in paths:
        session = load_session(path)
        for message in [session.frames[0], *(e.message for e in session.events)]:
            assert decode(encode(message), type(message)) == message


def _fields(model: type[BaseModel]) -> dict[str, Any]:
    example = next(e for e in EXAMPLES if type(e) is model)
    return example.model_dump(mode="json")


@pytest.mark.parametrize(
    ("model", "change", "where"),
    [
        (TrackerFrame, {"session": "s" * (MAX_ID_LEN + 1)}, "session"),
        (TrackerFrame, {"session": "line\nbreak"}, "session"),  # an id ends up in a log line
        (TrackerFrame, {"cell": "c" * (MAX_ID_LEN + 1)}, "cell"),
        (TrialInfo, {"participant": "p" * 200}, "participant"),
        (TrialInfo, {"source": "x" * 1025}, "source"),
        (HandPrediction, {"hyperparameters": {f"k{i}": 0.0 for i in range(65)}}, "hyperparameters"),
        (HandPrediction, {"hyperparameters": {"k" * 65: 0.0}}, "hyperparameters"),
        (HandPrediction, {"model": "m" * 65}, "model"),
        (RobotState, {"joints": [0.0] * 17}, "joints"),
        (ExecutorEvent, {"via": list(range(33))}, "via"),
        (ExecutorEvent, {"detail": "d" * 1025}, "detail"),
        (ServiceStatus, {"service": "s" * 129}, "service"),
        (ServiceStatus, {"rejected": {f"r{i}": 1 for i in range(65)}}, "rejected"),
        (ServiceStatus, {"rejected_by_key": {"k": {f"r{i}": 1 for i in range(65)}}}, "rejected_by_key.k"),
        (TrialSummary, {"streams": {f"s{i}": {} for i in range(65)}}, "streams"),
    ],
)
def test_a_value_over_its_fields_bound_is_a_schema_error_naming_it(
    model: type[BaseModel], change: dict[str, Any], where: str
) -> None:
    with pytest.raises(DecodeError) as caught:
        decode(msgpack.packb({**_fields(model), **change}), model)
    err = caught.value
    assert err.reason == "schema" and f"{model.__name__}.{where}" in str(err), err
    assert len(str(err)) < 400, str(err)


def test_what_the_runtime_may_put_in_a_status_is_within_its_bounds() -> None:
    """A status names rejections by the key they came on: any key Zenoh carries (up to ~64 KiB)
    and the 256 + 1 keys the node counts apart, each reason's detail cut by the codec."""
    key = "hri/c/" + "k" * 65_000
    detail = str(DecodeError("unknown_key", f"no stream is published on key {key}"))
    status = ServiceStatus.model_validate(
        {
            **_fields(ServiceStatus),
            "rejected_by_key": {
                key: {"unknown_key": 1},
                **{f"hri/c/x{i}": {"schema": 1} for i in range(256)},
            },
            "last_rejection": f"{key}: {detail}",
            "extra": {"recording": "/" + "r" * 4095, "seq hri/c/tracker/frame zid/1": "gaps 1 jumps 0"},
        }
    )
    assert decode(encode(status), ServiceStatus) == status
