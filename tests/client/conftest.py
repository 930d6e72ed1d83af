"""The browser every client test shares: one Chromium per module, skipped where it is missing."""

from __future__ import annotations

import pytest

from pipeline.client.browser import Browser, ClientUnavailable


@pytest.fixture(scope="module")
def browser():
    try:
        b = Browser()
    except ClientUnavailable as e:
        pytest.skip(f"real client unavailable: {e}")
    yield b
    b.close()
