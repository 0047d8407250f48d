"""Decoder plugin for the ``zenoh`` CLI (entry point group ``zenoh_cli.codecs.decoders``).

``zenoh subscribe -k 'hri/**' --decoder hapticflow`` prints each message as one line of JSON
with its schema; a payload that does not decode prints as ``{"key", "error"}`` instead of being
skipped, so bad input on the wire is visible.
"""

from __future__ import annotations

import json
from typing import Any

from schemas.codec import DecodeError
from schemas.codec import decode as decode_message
from schemas.keys import parse_key


def decode_to_dict(key: str, payload: bytes) -> dict[str, Any]:
    parsed = parse_key(key)
    if parsed.model is None:
        return {"key": key, "error": f"unknown_key: no hapticflow model for {key}", "bytes": len(payload)}
    try:
        message = decode_message(payload, parsed.model)
    except DecodeError as err:
        return {"key": key, "schema": parsed.model.schema_id(), "error": str(err)}  # type: ignore[attr-defined]
    return {"key": key, "schema": parsed.model.schema_id(), "message": message.model_dump(mode="json")}  # type: ignore[attr-defined]


def decode(key: Any, payload: bytes) -> str:
    return json.dumps(decode_to_dict(str(key), payload), separators=(",", ":"))
