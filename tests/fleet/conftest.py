"""Fleet tests: real processes in network namespaces. They need root and iproute2; each takes about a
minute or two of wall-clock time (mostly waiting out a fault), little CPU. ``-m "not fleet"`` skips them."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.fleet import netns


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "fleet: network-namespace fault injection (root, ~1-2 min each)")
    config.addinivalue_line("markers", "slow: over 3 min of wall-clock time (still run by `make test`)")


@pytest.fixture
def fabric() -> Iterator[netns.Fabric]:
    reason = netns.available()
    if reason:
        pytest.skip(reason)
    with netns.Fabric(robots=1) as f:
        yield f
