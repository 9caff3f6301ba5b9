"""Shared fixtures."""

from __future__ import annotations

import pytest

from support import REFERENCE_CASES


@pytest.fixture(params=REFERENCE_CASES, ids=[c["name"] for c in REFERENCE_CASES])
def ref_case(request: pytest.FixtureRequest) -> dict:
    return request.param
