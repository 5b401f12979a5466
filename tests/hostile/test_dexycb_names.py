"""Hostile DexYCB metadata (issue 12, finding 7): names from meta.yml must stay inside the root."""

from __future__ import annotations

import pytest

from sdfprep.errors import DatasetError

from ..dexycb_fixtures import small_reader


@pytest.mark.parametrize("name", ["../../../etc", "a/b", "..", "/abs", ""])
def test_mano_calib_and_serial_must_be_plain_names(dexycb_small, name):
    reader = small_reader(dexycb_small)
    with pytest.raises(DatasetError, match="plain file name"):
        reader.betas(name)
    with pytest.raises(DatasetError, match="plain file name"):
        reader.intrinsics(name)
