"""The pipeline's clock: the tracker's nominal frame rate, which every other stream answers one to one.

A frame's ``stamp`` is session time; frames come every ``FRAME_PERIOD_S`` of it (a recording's own
jitter aside), so counts of frames and spans of session time convert through these two.
"""

from __future__ import annotations

from typing import Final

FRAME_RATE_HZ: Final = 34.0  # the tracker's rate (the paper's VR frame loop)
FRAME_PERIOD_S: Final = 1.0 / FRAME_RATE_HZ  # the nominal time between two tracker frames, s
# A tracker's rate, from a slow head tracker to a 1 kHz motion-capture system (lsl-replay --rate)
MIN_TRACKER_RATE_HZ: Final = 1.0
MAX_TRACKER_RATE_HZ: Final = 1000.0
