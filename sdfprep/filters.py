"""The filter chain: one :class:`Rejection` per filter, in the order a build applies them.

A rejected sample's reason is ``"<key>: <why>"`` (``Rejection.NO_CONTACT.reason("vertex
distance 7.20 mm > 5.00 mm")``); the key is the enum's value, so a reason read back from a
manifest maps to its filter with :func:`rejection_of` and nowhere else parses it. The dataset
readers' prefilters (DexYCB: hand side, invalid frame), the pipeline's filters and the DexYCB
dry run all name their rejections with these members; the build's filter chain
(``manifest.json`` ``filter_chain``, printed by ``build-*`` and ``stats``) follows
:data:`FILTER_ORDER`.
"""

from __future__ import annotations

from enum import Enum


class Rejection(str, Enum):
    """Why a build rejects a sample; ``label`` names what the samples that pass it have."""

    SIDE = "side"
    INVALID_FRAME = "invalid_frame"
    IMPLAUSIBLE_HAND = "implausible_hand"
    NO_CONTACT = "no_contact"
    DOUBLE_SIDED_OBJECT = "double_sided_object"
    DOUBLE_SIDED_HAND = "double_sided_hand"
    NO_INTERIOR_OBJECT = "no_interior_object"
    NO_INTERIOR_HAND = "no_interior_hand"

    @property
    def label(self) -> str:
        return _LABELS[self]

    def reason(self, why: str) -> str:
        """The manifest's reason string: ``"<key>: <why>"``."""
        return f"{self.value}: {why}"


_LABELS = {
    Rejection.SIDE: "hand side",
    Rejection.INVALID_FRAME: "valid frame",
    Rejection.IMPLAUSIBLE_HAND: "plausible hand annotation",
    Rejection.NO_CONTACT: "contact",
    Rejection.DOUBLE_SIDED_OBJECT: "object double-sided test",
    Rejection.DOUBLE_SIDED_HAND: "hand double-sided test",
    Rejection.NO_INTERIOR_OBJECT: "object has an inside",
    Rejection.NO_INTERIOR_HAND: "hand has an inside",
}

#: (key, label) in the order a build applies the filters (the enum's order).
FILTER_ORDER = tuple((r.value, r.label) for r in Rejection)


def implausible_hand(dataset: str, wrist_discrepancy: float) -> str | None:
    """The ``implausible_hand`` rule, shared by the build and the DexYCB dry run: why the
    dataset's wrist joint is too far (metres) from the wrist of its own MANO hand
    (``tolerances.WRIST_DISCREPANCY_MAX_M``; NaN is implausible too), or None when it is not
    or the dataset has no limit."""
    from .tolerances import WRIST_DISCREPANCY_MAX_M

    limit = WRIST_DISCREPANCY_MAX_M.get(dataset)
    if limit is None or wrist_discrepancy <= limit:
        return None
    return (f"the dataset's wrist joint is {wrist_discrepancy * 1e3:.2f} mm from the wrist of "
            f"its MANO hand (> {limit * 1e3:.2f} mm)")


def reason_key(reason: str) -> str:
    """The filter key of a reason string (``"no_contact: ..."`` -> ``"no_contact"``)."""
    return reason.split(":", 1)[0].strip() if reason else ""


def rejection_of(reason: str) -> Rejection | None:
    """The :class:`Rejection` a reason string names, or None (a reader's own key)."""
    try:
        return Rejection(reason_key(reason))
    except ValueError:
        return None


def filter_chain(total: int, rejected: dict, failed: int) -> list:
    """[(step, samples remaining), ...]: the split, then after each filter that removed any
    (:data:`FILTER_ORDER`, then any other key a reader used), then errors."""
    chain = [["input samples", total]]
    left = total
    for key, label in FILTER_ORDER:
        if rejected.get(key):
            left -= rejected[key]
            chain.append([label, left])
    known = {key for key, _ in FILTER_ORDER}
    for key, n in rejected.items():  # any other filter a reader may add
        if key not in known:
            left -= n
            chain.append([key, left])
    if failed:
        left -= failed
        chain.append(["without errors", left])
    return chain
