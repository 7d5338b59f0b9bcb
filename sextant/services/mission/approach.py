"""Which way to approach a mark: the text's direction, or the opposite one when that will see more.

The seed tries a point from its text direction and, when the pose is not good enough, from the
opposite one (000 §5.4.3). A refused attempt costs a run-up, a turn and a second run-up. With a
180 degree laser the two directions see complementary halves of the hall, and which half holds
enough of them is known before driving there: from the gate's answers nearby (refused at this
heading a few metres back and passed the opposite one: the same views are ahead) and from the map
(:mod:`visibility`: the entities the laser would use along the run-up; a pillar near enough for a
fit of its outline is what brings the estimate's map share under the gate). :class:`ApproachChooser`
starts the other way when the answers nearby say so, or when the map shows no near pillar this
way and one that way and no answer nearby says this way passed. It uses only what a real robot has.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from sextant.services.mission.marking import RunUp
from sextant.services.mission.visibility import MapView, View
from sextant.world.geometry import Pose2, wrap_angle


@dataclass(frozen=True)
class ApproachConfig:
    """The ``[mission.approach]`` table."""

    enabled: bool = False
    """Off by default: on tuning seed 7's first 50 points it cut the gate's retries from 7 to 1 and
    the mean error from 8.4 to 7.8 mm, but started 31 of 50 points the other way, and the turns
    for the second texts and the longer ways made the mission 1358 s instead of 1084 s; the time
    target (3 h for the fair) is the tighter one now."""
    memory_m: float = 15.0
    """A gate answer within this of a point tells about approaching it at the same heading."""
    memory_heading_rad: float = math.radians(30.0)
    memory_points: int = 40
    """How many recent answers are remembered."""
    near_pillars: int = 1
    """Start the other way when the text direction's run-up has fewer pillars near enough for a
    fit of their outline (five beams or more) than this and the other way has this many. Seed
    1000's first 150 points (eval events): a run-up with none was refused 61 % of the time, one
    with at least one 22 %; the count of walls or far pillars did not tell (34-52 %)."""

    def validate(self) -> None:
        if self.memory_m <= 0 or self.memory_heading_rad <= 0 or self.memory_points < 1:
            raise ValueError("approach: memory_m, memory_heading_rad and memory_points must be positive")
        if self.near_pillars < 1:
            raise ValueError("approach: near_pillars must be at least 1")


@dataclass(frozen=True)
class Outcome:
    x_m: float
    y_m: float
    yaw_rad: float
    ok: bool


class ApproachChooser:
    def __init__(self, config: ApproachConfig, view: MapView | None, mount: Pose2) -> None:
        config.validate()
        self.config, self.view, self.mount = config, view, mount
        self.outcomes: deque[Outcome] = deque(maxlen=config.memory_points)

    def record(self, xy_m: tuple[float, float], yaw_rad: float, ok: bool) -> None:
        """The gate's answer (or a mark made) at a point approached along ``yaw_rad``."""
        self.outcomes.append(Outcome(xy_m[0], xy_m[1], yaw_rad, ok))

    def remembered(self, xy_m: tuple[float, float], yaw_rad: float) -> bool | None:
        """The latest answer near ``xy_m`` at about this heading (None: none)."""
        cfg = self.config
        for o in reversed(self.outcomes):
            near = math.dist(xy_m, (o.x_m, o.y_m)) <= cfg.memory_m
            if near and abs(float(wrap_angle(o.yaw_rad - yaw_rad))) <= cfg.memory_heading_rad:
                return o.ok
        return None

    def predicted(self, run: RunUp) -> View | None:
        """What the map says the laser will use on this run-up (None without a map)."""
        if self.view is None:
            return None
        sx, sy = run.start_m
        px, py = run.point_m
        f = (0.0, 0.5, 1.0)
        return self.view.view(
            [Pose2(sx + t * (px - sx), sy + t * (py - sy), run.yaw_rad).compose(self.mount) for t in f]
        )

    def choose(
        self, xy_m: tuple[float, float], yaw_rad: float, run_for: Callable[[float], RunUp]
    ) -> tuple[float, str]:
        """The heading to try first (``yaw_rad`` or its opposite) and why."""
        if not self.config.enabled:
            return yaw_rad, ""
        back = float(wrap_angle(yaw_rad + math.pi))
        here, there = self.remembered(xy_m, yaw_rad), self.remembered(xy_m, back)
        if here is False and there is True:
            # What the robot now knows here (it will not try this heading): the next points on the
            # line start the other way too, not only those within memory_m of the last refusal.
            self.record(xy_m, yaw_rad, False)
            return back, "refused at this heading nearby, passed the opposite one"
        ahead, behind = self.predicted(run_for(yaw_rad)), self.predicted(run_for(back))
        if here is True or ahead is None or behind is None:
            return yaw_rad, ""
        if ahead.pillars_near < self.config.near_pillars <= behind.pillars_near:
            near = f"{behind.pillars_near} near pillar(s) that way, {ahead.pillars_near} this way"
            return back, f"the map shows {near}"
        return yaw_rad, ""
