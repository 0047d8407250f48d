"""A warning per kind at most once per interval, with the count of those held back."""

import pytest

from services.runtime.throttle import Throttle

pytestmark = pytest.mark.unit


def test_a_kind_is_said_once_per_interval_and_counts_what_it_held_back() -> None:
    throttle = Throttle(5.0)
    assert throttle.due("a", 100.0) == 0  # the first is said at once
    assert throttle.due("a", 101.0) is None and throttle.due("a", 104.9) is None
    assert throttle.due("b", 101.0) == 0  # another kind has its own interval
    assert throttle.due("a", 105.0) == 2  # said again, with the two held back
    assert throttle.due("a", 105.1) is None
