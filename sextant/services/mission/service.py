"""The mission service process: the :class:`MissionCore` on the bus, plus the file work it must not do.

The shell loads a job (``<jobs_dir>/<job>.xml``, or its report ``<job>.report.xml`` when one exists,
which resumes it), and rewrites the report atomically after every point. A command on
``sx/<robot>/mission_cmd`` naming another job loads that job first. With ``map_path`` set, the map
is read once and every mark's scan is checked against it (:mod:`~sextant.services.mission.mapcheck`),
and, with ``[mission.approach] enabled``, each point's first direction is chosen from what the map
says the laser will see (:mod:`~sextant.services.mission.approach`).
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from google.protobuf.message import Message

from sextant.schemas import MissionCommand
from sextant.services.bus import streams as st
from sextant.services.bus.core import Output
from sextant.services.bus.shell import ServiceContext
from sextant.services.mission.core import MissionConfig, MissionCore
from sextant.services.mission.mapcheck import MapSurfaces
from sextant.services.mission.plan import plan, route_length_m
from sextant.services.mission.visibility import MapView
from sextant.world.map import read_dxf
from sextant.world.mission import MissionError, load_mission, write_mission

log = logging.getLogger(__name__)


def job_paths(jobs_dir: str | Path, job: str) -> tuple[Path, Path]:
    """(mission file, report file) of a job name."""
    directory = Path(jobs_dir)
    stem = Path(job).stem if job.endswith(".xml") else job
    return directory / f"{stem}.xml", directory / f"{stem}.report.xml"


class MissionShell:
    def __init__(self, ctx: ServiceContext, config: MissionConfig) -> None:
        self.ctx = ctx
        self.config = config
        surfaces, view = None, None
        if config.map_path:
            given = read_dxf(config.map_path)
            surfaces, view = MapSurfaces(given, config.map_check.sample_m), MapView(given)
            log.info("map check: the laser is checked against %s before each mark", config.map_path)
        self.core = MissionCore(ctx.robot, config, surfaces=surfaces, view=view)
        self.lock = threading.Lock()
        self._written = 0
        self.job = ""

    def load(self, job: str) -> list[Output]:
        mission, report = job_paths(self.config.jobs_dir, job)
        source = report if report.exists() else mission
        try:
            points = load_mission(source)
        except (MissionError, OSError) as exc:
            log.error("cannot load job %s: %s", job, exc)
            return self.core._alert_info("mission.job", f"cannot load job {job}: {exc}")
        if self.config.plan_order:
            planned = plan(points)
            log.info(
                "job %s: planned order, %.0f m -> %.0f m",
                job,
                route_length_m(points),
                route_length_m(planned),
            )
            points = planned
        log.info("job %s: %d points from %s", job, len(points), source)
        self.job = job
        outputs = self.core.load(points, job)
        self._written = self.core.report_version
        return outputs

    def on_message(self, key: str, msg: Message) -> None:
        with self.lock:
            outputs: list[Output] = []
            if isinstance(msg, MissionCommand) and msg.job and msg.job != self.job:
                outputs += self.load(msg.job)
            outputs += self.core.handle(key, msg)
            self._write_report()
        self.ctx.emit(outputs)

    def _write_report(self) -> None:
        if self.core.report_version == self._written or not self.job:
            return
        _, report = job_paths(self.config.jobs_dir, self.job)
        write_mission(report, self.core.points)
        self._written = self.core.report_version


def run(ctx: ServiceContext) -> None:
    config = ctx.table(MissionConfig)
    shell = MissionShell(ctx, config)
    if config.job:
        ctx.emit(shell.load(config.job))
        if config.autostart:
            ctx.emit(shell.core.start())
    for keyexpr, typ in shell.core.inputs().items():
        stream = st.stream_for_key(keyexpr)
        qos = stream.qos if stream else st.COMMAND
        ctx.bus.subscribe(keyexpr, shell.on_message, typ, qos)
    ctx.stop.wait()
    with shell.lock:
        ctx.emit(shell.core.stop())
