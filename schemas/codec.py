"""The one msgpack codec: ``encode`` a model, ``decode`` bytes into a validated model.

Every adapter uses this pair and no core ever does. ``decode`` raises ``DecodeError`` whose
``reason`` is one of ``REASONS`` and whose message names the offending value.
"""

from __future__ import annotations

import math
import threading
from typing import Any, TypeVar

import msgpack
from pydantic import BaseModel, ValidationError

ENCODING_PREFIX = "application/msgpack"
REASONS = (
    "undecodable",  # not msgpack at all, or truncated
    "not_a_map",  # msgpack, but not a map of fields
    "non_finite",  # a NaN or an infinity anywhere in the payload
    "schema",  # a map that violates the model (missing, extra or mistyped fields)
    "too_large",  # over the model's MAX_BYTES, a map over its MAX_MAP_LEN, or nested too deep
    "wrong_cell",  # a valid message for another cell than the one served
    "duplicate_seq",  # the same seq again from the same publisher
    "out_of_order",  # a seq lower than one already seen
    "unknown_key",  # a key expression that carries no known model
    "handler_error",  # a valid message the service's core failed on (a bug: logged with its traceback)
)

M = TypeVar("M", bound=BaseModel)


class DecodeError(ValueError):
    """A payload that cannot become a message; ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, detail: str) -> None:
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def encoding_for(model: type[BaseModel]) -> str:
    """Zenoh encoding string, e.g. ``application/msgpack;HandPrediction/1``."""
    return f"{ENCODING_PREFIX};{model.schema_id()}"  # type: ignore[attr-defined]


class _Packers(threading.local):
    """One reusable packer per thread (``packb`` builds one per call; queryables reply on Zenoh's
    threads, so the packer is not shared across threads)."""

    def __init__(self) -> None:
        self.packer = msgpack.Packer(use_bin_type=True)


_packers = _Packers()


def encode(message: BaseModel) -> bytes:
    data: bytes = _packers.packer.pack(message.__pydantic_serializer__.to_python(message))
    return data


def _preview(payload: bytes, limit: int = 32) -> str:
    head = payload[:limit]
    return repr(head) + ("…" if len(payload) > limit else "") + f" ({len(payload)} bytes)"


# a model's MAX_BYTES / MAX_MAP_LEN (schemas/messages.py), these where it states none
DEFAULT_MAX_BYTES = 64 * 1024  # a tracker frame is ~300 bytes
DEFAULT_MAX_MAP_LEN = 256  # entries in any one map: a model has ~10 fields
LARGE_MAX_BYTES = 16 * 1024 * 1024  # trial summaries and replies: a long trial, every cell served
LARGE_MAX_MAP_LEN = 65536


def max_bytes(model: type[BaseModel]) -> int:
    """The largest payload ``model`` is decoded from (its ``MAX_BYTES``)."""
    return int(getattr(model, "MAX_BYTES", DEFAULT_MAX_BYTES))


def max_map_len(model: type[BaseModel]) -> int:
    """The longest map ``model``'s payload may hold (its ``MAX_MAP_LEN``)."""
    return int(getattr(model, "MAX_MAP_LEN", DEFAULT_MAX_MAP_LEN))


def check_size(size: int, model: type[BaseModel]) -> None:
    """``too_large`` before any byte is read: a hostile payload costs a length comparison."""
    limit = max_bytes(model)
    if size > limit:
        raise DecodeError("too_large", f"payload of {size} bytes for {model.__name__} (at most {limit})")


def unpack(payload: bytes, max_map_len: int = DEFAULT_MAX_MAP_LEN) -> dict[str, Any]:
    """msgpack bytes → a plain field map, with the reasons ``undecodable``, ``not_a_map`` and
    ``too_large`` (a map longer than ``max_map_len``, or deeper than msgpack's stack)."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_map_len=max_map_len)
    except msgpack.StackError:
        raise DecodeError("too_large", f"nested deeper than msgpack's stack: {_preview(payload)}") from None
    except ValueError as exc:
        if "exceeds max_" in str(exc):  # msgpack's own limits (map, array, str, bin lengths)
            raise DecodeError("too_large", f"{exc} in payload {_preview(payload)}") from None
        raise DecodeError("undecodable", f"{type(exc).__name__} on payload {_preview(payload)}") from None
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError("undecodable", f"{type(exc).__name__} on payload {_preview(payload)}") from None
    if not isinstance(obj, dict):
        raise DecodeError("not_a_map", f"payload is a msgpack {type(obj).__name__}: {_preview(payload)}")
    return obj


def _path(loc: tuple[int | str, ...]) -> str:
    """A pydantic error location as ``hand[1]`` / ``streams.tracker/frame.messages``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "<root>"


def decode(payload: bytes, model: type[M]) -> M:
    """Bytes → validated ``model`` instance, or ``DecodeError``."""
    check_size(len(payload), model)
    fields = unpack(payload, max_map_len(model))
    try:
        return model.model_validate(fields)
    except ValidationError as exc:
        errors = exc.errors()
        # NaN and infinity are refused by the models (allow_inf_nan=False): name them apart
        non_finite = next((e for e in errors if e["type"] == "finite_number"), None)
        if non_finite is not None:
            where = _path(non_finite["loc"])
            raise DecodeError("non_finite", f"field {where} = {non_finite['input']!r}") from None
        first = errors[0]
        where = _path(first["loc"])
        got = repr(first.get("input"))[:80]
        detail = f"{model.__name__}.{where}: {first['msg']} (got {got}; {exc.error_count()} error(s))"
        raise DecodeError("schema", detail) from None


def encode_attachment(pub_wall: float) -> bytes:
    """The Zenoh attachment of every sample: the wall time of publication."""
    data: bytes = _packers.packer.pack({"pub_wall": pub_wall})
    return data


def decode_attachment(raw: bytes | None) -> float | None:
    """Publication wall time from an attachment, None if absent or malformed."""
    if not raw:
        return None
    try:
        value = msgpack.unpackb(raw)["pub_wall"]
    except Exception:
        return None
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else None
