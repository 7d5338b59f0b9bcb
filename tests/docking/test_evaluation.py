"""``sextant eval docking``'s scenarios: the seed's nine start points, then random starts inside the
hand-over envelope, all under light drawn from 7-90 lux."""

from __future__ import annotations

import math

from sextant.services.docking.evaluation import SEED_STARTS, scenarios


def test_runs_beyond_nine_start_at_random_inside_the_envelope() -> None:
    cases = scenarios(60, seed=5)
    seed_points = {(round(s.lateral_m, 3), round(math.degrees(s.yaw_rad), 3)) for s in cases[:9]}
    assert seed_points == {(lat, yaw) for lat, yaw in SEED_STARTS}
    assert [sum(1 for s in cases[:9] if s.lateral_m == lat) for lat, _ in SEED_STARTS] == [3, 3, 3]
    random = cases[9:]
    assert all(abs(s.lateral_m) <= 0.1 and abs(math.degrees(s.yaw_rad)) <= 10.0 for s in random)
    assert len({round(s.lateral_m, 6) for s in random}) == len(random), "each random start differs"
    assert min(s.lateral_m for s in random) < -0.05 < 0.05 < max(s.lateral_m for s in random)
    assert all(7.0 <= s.lux <= 90.0 for s in cases)
    assert min(s.lux for s in cases) < 20.0 and max(s.lux for s in cases) > 60.0, "both light regimes"
    assert [s.seed for s in cases] == list(range(5, 65))
    assert scenarios(60, seed=5) == cases, "the same seed gives the same runs"
