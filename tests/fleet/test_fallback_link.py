"""The broad link gone, the fallback radio (480 bit/s) left: summaries get through by themselves, then the
full records once the broad link returns, none lost or duplicated (``002_…`` §3.4: the Mote network).

Robot and base joined by two veths: the broad link (TLS between the routers) and the fallback radio
(tbf 480 bit/s both ways; the robot's mote bridge over TLS, nothing over 96 B let onto it). The robot's
outbox sender sees acknowledgements stop and starts sending compact summaries; nobody tells it to.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.conftest import Processes, wait_for
from tests.fleet.deployed import Deployed, faults, stored, summaries
from tests.fleet.netns import Fabric, available

COUNT = 30
RATE_HZ = 0.5
CUT_S = 30.0
MOTE_RATE_BIT_S = 480


@pytest.fixture
def narrow_fabric():
    reason = available()
    if reason:
        pytest.skip(reason)
    with Fabric(robots=1, narrow=True) as f:
        yield f


@pytest.mark.fleet
@pytest.mark.timeout(360)
def test_summaries_cross_the_fallback_radio_then_full_records_follow(
    narrow_fabric: Fabric, procs: Processes, tmp_path: Path
) -> None:
    broad, narrow = narrow_fabric.links[0], narrow_fabric.narrow_links[0]
    narrow.shape(MOTE_RATE_BIT_S)
    fleet = Deployed(narrow_fabric, procs, tmp_path)
    fleet.start_base()
    fleet.start_robot("r1")
    fleet.wait_mote_up("r1")
    fleet.sender("r1", COUNT, RATE_HZ)
    inbox = fleet.inbox_path
    wait_for(lambda: len(stored(inbox, "r1")) >= 3, 60, "the first records over the broad link")
    assert summaries(inbox, "r1") == [], "summaries were sent while the broad link worked"

    broad.cut()
    cut_at = time.monotonic()
    held = len(stored(inbox, "r1"))
    wait_for(lambda: summaries(inbox, "r1"), CUT_S, "a summary over the fallback radio")
    time.sleep(max(0.0, CUT_S - (time.monotonic() - cut_at)))
    during = stored(inbox, "r1")
    previews = summaries(inbox, "r1")
    broad.restore()

    assert len(during) <= held + 3, "full records crossed while the broad link was down"
    seqs = [seq for _robot, _source, seq, _stream in previews]
    assert len(seqs) == len(set(seqs)), "a summary was stored twice"
    assert len(seqs) >= 5 and min(seqs) > held - 3, f"summaries of records made during the cut: {seqs}"
    wait_for(lambda: len(stored(inbox, "r1")) >= COUNT, 90, "every full record after the link returned")
    time.sleep(2.0)  # a late duplicate would show now
    assert stored(inbox, "r1") == list(range(1, COUNT + 1)), "a record was lost, duplicated or reordered"
    assert ("r1", "basestation", "presence.lost") in faults(inbox), "the operator was not told"
    print(f"{len(seqs)} summaries over 480 bit/s during a {CUT_S:.0f} s cut; all {COUNT} records once")
