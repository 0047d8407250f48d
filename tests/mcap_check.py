"""A recording read with the ``mcap`` reader, ``jsonschema`` and ``protobuf`` alone, as any tool
would read it: JSON channels against their JSON Schemas, protobuf ones (the 3D scene) against the
file descriptors their schemas carry."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def protobuf_reader(name: str, data: bytes) -> Callable[[bytes], Any]:
    files = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name)).FromString


def _json_reader(validator: Any) -> Callable[[bytes], Any]:
    def check(data: bytes) -> Any:
        value = json.loads(data)
        validator.validate(value)
        return value

    return check


def validate_with_mcap_alone(path: Path) -> dict[str, int]:
    """Every message of ``path`` decoded per its channel's encoding and checked against its
    channel's schema, with the mcap reader, jsonschema and protobuf only; the count per topic."""
    counts: dict[str, int] = {}
    checks: dict[int, Callable[[bytes], Any]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None, channel.topic
            if schema.id not in checks:  # the schema itself checked once, then each message
                if channel.message_encoding == "protobuf":
                    assert schema.encoding == "protobuf" and schema.name.startswith("foxglove."), schema.name
                    checks[schema.id] = protobuf_reader(schema.name, schema.data)
                else:
                    assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
                    document = json.loads(schema.data)
                    kind = jsonschema.validators.validator_for(document)
                    kind.check_schema(document)
                    checks[schema.id] = _json_reader(kind(document))
            checks[schema.id](message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts
