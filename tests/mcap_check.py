"""A recording read with the ``mcap`` reader and ``jsonschema`` alone, as any tool would read it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
from mcap.reader import make_reader


def validate_with_mcap_alone(path: Path) -> dict[str, int]:
    """Every message of ``path`` decoded per its channel's encoding and validated against its
    channel's JSON Schema, with the mcap reader and jsonschema only; the count per topic."""
    counts: dict[str, int] = {}
    validators: dict[int, Any] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert channel.message_encoding == "json"
            assert schema is not None and schema.encoding == "jsonschema"
            if schema.id not in validators:  # the schema itself checked once, then each message
                document = json.loads(schema.data)
                kind = jsonschema.validators.validator_for(document)
                kind.check_schema(document)
                validators[schema.id] = kind(document)
            validators[schema.id].validate(json.loads(message.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts
