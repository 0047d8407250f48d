"""Which LSL streams the bridge reads and which channels carry what (pure: no liblsl here).

A selector names a stream by one of its properties — ``name=HandPose``, ``type=Gaze``,
``source_id=vive-1`` (a bare word is a name) — and may map its channels itself
(``name=UnityHand;channels=hand_x,hand_y,hand_z``) where the stream's own labels are not
hapticflow's (``schemas/lsl.py``). A stream is checked against what it says of itself (its
channel count, format and labels) before a sample of it is read; one that does not fit is refused
with the reason, and the bridge goes on looking for one that does.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal

from schemas.codec import clip
from schemas.lsl import LABELS, TrackerField
from services.runtime.refusal import StartRefused

Property = Literal["name", "type", "source_id"]
PROPERTIES: Final[tuple[Property, ...]] = ("name", "type", "source_id")
NUMERIC_FORMATS: Final = frozenset({"float32", "double64"})  # a pose in metres needs a fraction
_BY_LABEL: Final = {label: (f, i) for f, labels in LABELS.items() for i, label in enumerate(labels)}


class SelectorRefused(StartRefused):
    """A selector that names no stream: the one line to print."""


class StreamRefused(ValueError):
    """A resolved stream that cannot be read as a tracker's: why, in one line."""


@dataclass(frozen=True)
class StreamSelector:
    prop: Property
    value: str
    channels: tuple[str, ...] | None = None  # the labels to read the channels as, in order

    @classmethod
    def parse(cls, text: str) -> StreamSelector:
        head, _, rest = text.strip().partition(";")
        prop, sep, value = head.partition("=")
        if not sep:
            prop, value = "name", head
        prop, value = prop.strip(), value.strip()
        if prop not in PROPERTIES or not value:
            raise SelectorRefused(f"LSL stream {text!r}: give name=, type= or source_id= and a value")
        channels = None
        if rest:
            key, sep, labels = rest.partition("=")
            if key.strip() != "channels" or not sep:
                raise SelectorRefused(f"LSL stream {text!r}: after ';' only channels=LABEL,LABEL,...")
            channels = tuple(label.strip() for label in labels.split(","))
            unknown = [label for label in channels if label and label not in _BY_LABEL]
            if unknown:
                raise SelectorRefused(
                    f"LSL stream {text!r}: unknown channel labels {unknown}; known: {sorted(_BY_LABEL)}"
                    " (an empty label skips a channel)"
                )
        return cls(prop, value, channels)

    def __str__(self) -> str:
        return f"{self.prop}={self.value}"


def selectors(streams: Sequence[str], markers: str) -> tuple[list[StreamSelector], StreamSelector | None]:
    """The tracker streams' selectors and the marker stream's ('' for none)."""
    parsed = [StreamSelector.parse(s) for s in streams]
    if not parsed:
        raise SelectorRefused("lsl_streams names no stream: give the one carrying the hand")
    return parsed, StreamSelector.parse(markers) if markers.strip() else None


@dataclass(frozen=True)
class StreamDescription:
    """What an LSL stream says of itself (its ``StreamInfo``, read by ``lsl.py``)."""

    name: str
    type: str
    source_id: str
    channel_count: int
    channel_format: str
    nominal_srate: float
    labels: tuple[str | None, ...] | None = None

    def matches(self, selector: StreamSelector) -> bool:
        return bool(getattr(self, selector.prop) == selector.value)

    def __str__(self) -> str:
        return f"LSL stream {self.name!r} (type {self.type!r}, source_id {self.source_id!r})"


@dataclass(frozen=True)
class Layout:
    """A stream's fields and the channel of each component."""

    stream: str
    fields: Mapping[TrackerField, tuple[int, ...]]

    def values(self, sample: Sequence[float]) -> dict[TrackerField, tuple[float, ...] | None]:
        """Each field's components of one sample; None for a field with a NaN among them (absent)."""
        out: dict[TrackerField, tuple[float, ...] | None] = {}
        for field, channels in self.fields.items():
            value = tuple(float(sample[c]) for c in channels)
            out[field] = None if any(math.isnan(v) for v in value) else value
        return out


def layout_of(desc: StreamDescription, selector: StreamSelector) -> Layout:
    """The stream's layout from its labels (or the selector's); ``StreamRefused`` where it has none."""
    if desc.channel_format not in NUMERIC_FORMATS:
        raise StreamRefused(
            f"{desc}: channel format {desc.channel_format}, not one of {sorted(NUMERIC_FORMATS)}"
        )
    if not desc.nominal_srate >= 0:
        raise StreamRefused(f"{desc}: nominal rate {desc.nominal_srate!r}")
    labels: Sequence[str | None] | None = selector.channels or desc.labels
    if labels is None or not any(labels):
        raise StreamRefused(
            f"{desc}: its channels carry no labels; label them (e.g. {', '.join(LABELS[TrackerField.HAND])})"
            " or map them with ';channels=...'"
        )
    if len(labels) != desc.channel_count:
        raise StreamRefused(
            f"{desc}: {desc.channel_count} channels but {len(labels)} labels"
            f" ({clip(','.join(label or '' for label in labels), 120)})"
        )
    found: dict[TrackerField, dict[int, int]] = {}
    for channel, label in enumerate(labels):
        if not label or label not in _BY_LABEL:
            continue  # a channel hapticflow does not read (a button, a confidence)
        field, component = _BY_LABEL[label]
        if component in found.setdefault(field, {}):
            raise StreamRefused(f"{desc}: the label {label!r} twice")
        found[field][component] = channel
    fields: dict[TrackerField, tuple[int, ...]] = {}
    for field, components in found.items():
        missing = [LABELS[field][i] for i in range(len(LABELS[field])) if i not in components]
        if missing:
            raise StreamRefused(f"{desc}: {field} lacks the channels {missing}")
        fields[field] = tuple(components[i] for i in range(len(LABELS[field])))
    if not fields:
        raise StreamRefused(
            f"{desc}: none of its labels is a tracker field's ({clip(str(list(labels)), 120)})"
        )
    return Layout(desc.name, fields)


def check_layouts(layouts: Iterable[Layout], need_hand: bool = True) -> None:
    """Every field from one stream only, and (``need_hand``) the hand from one of them."""
    owner: dict[TrackerField, str] = {}
    for layout in layouts:
        for field in layout.fields:
            if field in owner:
                raise StreamRefused(f"{field} comes from both {owner[field]!r} and {layout.stream!r}")
            owner[field] = layout.stream
    if need_hand and TrackerField.HAND not in owner:
        raise StreamRefused(f"no stream carries the hand ({', '.join(LABELS[TrackerField.HAND])})")
