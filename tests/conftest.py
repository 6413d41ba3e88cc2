"""Suite-wide collection order."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tiny pipeline first (about a third of the suite's time, one module fixture):
    under ``make test``'s workers it starts at once while the other worker runs the rest."""
    items.sort(key=lambda item: item.path.name != "test_pipeline.py")  # stable: else as found
