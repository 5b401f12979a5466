"""sdfprep.filters, the one filter chain of the build, the dry run, stats and pictures: its
order and labels, the reason strings and their keys, the implausible-hand rule and the
remaining-samples chain, against the rules written out here (docs/format.md, README)."""

from __future__ import annotations

import math

import pytest

from sdfprep.filters import (
    FILTER_ORDER,
    Rejection,
    filter_chain,
    implausible_hand,
    reason_key,
    rejection_of,
)


def test_the_order_and_labels_of_the_filters():
    assert FILTER_ORDER == (
        ("side", "hand side"),
        ("invalid_frame", "valid frame"),
        ("implausible_hand", "plausible hand annotation"),
        ("no_contact", "contact"),
        ("double_sided_object", "object double-sided test"),
        ("double_sided_hand", "hand double-sided test"),
        ("no_interior_object", "object has an inside"),
        ("no_interior_hand", "hand has an inside"),
    )
    assert Rejection.NO_CONTACT.label == "contact"
    assert Rejection.NO_CONTACT.reason("6.1 mm apart") == "no_contact: 6.1 mm apart"


@pytest.mark.parametrize("reason, key", [
    ("no_contact: 6.1 mm apart", "no_contact"),
    ("double_sided_object: 12 % of triangles seen from both sides: x", "double_sided_object"),
    ("  side : left hand", "side"),
    ("mine", "mine"),
    ("", ""),
    (None, ""),
])
def test_reason_key_is_the_text_before_the_first_colon(reason, key):
    assert reason_key(reason) == key


def test_rejection_of_names_the_filter_or_none():
    assert rejection_of("implausible_hand: 7 mm") is Rejection.IMPLAUSIBLE_HAND
    assert rejection_of("no_interior_hand: none") is Rejection.NO_INTERIOR_HAND
    assert rejection_of("a reader's own: x") is None
    assert rejection_of("") is None


def test_implausible_hand_limits_per_dataset():
    assert implausible_hand("obman", 0.005) is None  # at the 5 mm limit: plausible
    assert implausible_hand("obman", 0.0) is None
    assert implausible_hand("obman", 0.00601) == (
        "the dataset's wrist joint is 6.01 mm from the wrist of its MANO hand (> 5.00 mm)")
    assert implausible_hand("dexycb", 0.001) is None  # the 1 mm limit
    assert implausible_hand("dexycb", 0.00125) == (
        "the dataset's wrist joint is 1.25 mm from the wrist of its MANO hand (> 1.00 mm)")
    assert implausible_hand("dexycb", math.nan).startswith("the dataset's wrist joint is nan")
    assert implausible_hand("toy", 1.0) is None  # no limit for other datasets


def test_filter_chain_counts_what_each_filter_left():
    chain = filter_chain(100, {"no_contact": 10, "side": 5, "double_sided_hand": 0,
                               "a reader's own": 2}, 3)
    assert chain == [["input samples", 100], ["hand side", 95], ["contact", 85],
                     ["a reader's own", 83], ["without errors", 80]]
    assert filter_chain(7, {}, 0) == [["input samples", 7]]
    assert filter_chain(7, {"no_interior_object": 7}, 0) == [["input samples", 7],
                                                            ["object has an inside", 0]]
