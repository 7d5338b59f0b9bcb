"""A robot's reported phone estimate that falls into doubt is withdrawn at the base, not kept."""

from __future__ import annotations

import numpy as np

from sextant.drivers.sim.wifi import WifiConfig, WifiScanner, make_phone
from sextant.schemas import Detection, Header, PoseEstimate, PoseStatus
from sextant.services.basestation.fusion import FleetFusion
from sextant.services.detector.core import DetectorConfig, DetectorCore
from tests.detector.samples import l_shape

NS = 1_000_000_000


def drive(core: DetectorCore, scanner: WifiScanner, path_m: np.ndarray, t0_s: int) -> list[Detection]:
    out = []
    for k, p in enumerate(path_m):
        stamp = (t0_s + k) * NS
        pose = PoseEstimate(header=Header(stamp_ns=stamp, robot="r1"), x_m=p[0], y_m=p[1], z_m=p[2])
        pose.status = PoseStatus.POSE_STATUS_LOCALISED
        core.handle("sx/r1/pose", pose)
        out += [o.msg for o in core.handle("sx/r1/wifi", scanner.measure(stamp, p, 0))]
    return out


def test_an_estimate_in_doubt_is_withdrawn_once_and_sent_again_when_sharp() -> None:
    rng = np.random.default_rng(4)
    scanner = WifiScanner([make_phone(12.0, 6.0, 0.5, 0, rng)], {}, WifiConfig(), rng)
    core = DetectorCore("r1", DetectorConfig(emit_period_s=0.0))
    fusion = FleetFusion()
    path = l_shape(20.0)
    sent = drive(core, scanner, path, 0)
    assert sent and all(d.evidence_count > 0 for d in sent)
    for d in sent:
        fusion.handle("sx/base/records/r1/detection", d)
    assert fusion.joint_phone(sent[0].id) is not None
    core.config.max_report_sigma_m = 1e-6  # every estimate is now too vague to report
    doubt = drive(core, scanner, path[::-1], len(path))
    assert [d.evidence_count for d in doubt] == [0]  # one withdrawal, nothing else
    fusion.handle("sx/base/records/r1/detection", doubt[0])
    assert fusion.joint_phone(sent[0].id) is None and fusion.report()["phone"] == []
    core.config.max_report_sigma_m = 15.0
    again = drive(core, scanner, path[:3], 2 * len(path))
    assert again and again[0].evidence_count > 0  # at once, though it has hardly moved
