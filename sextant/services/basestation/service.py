"""The base station service: receives every robot's records, stores them once, acknowledges them,
corrects their stamps by the robot's measured clock offset and republishes them for the fleet.

A record is only accepted once the sending service's clock offset is known (a probe is sent as soon
as its liveliness token appears), so every stored stamp is a corrected one. An envelope that is not what
it claims (robot in the header other than the key's, an unknown record stream, a type that is not the
stream's, larger than :data:`MAX_RECORD_BYTES`) is refused and counted, never stored.

The operator hears of faults as ``Alert`` records at ``sx/base/records/<robot>/alert`` (kept in the
inbox's ``faults`` too): a robot service gone from the bus (``presence.lost``) and back
(``presence.back``), a clock off, a fault a robot reports outside its outbox (``outbox.full``), a robot's
link so slow or lossy that its health reports arrive late (``link.degraded``, ``link.recovered``:
:class:`LinkWatch`), and the base station itself restarted (``base.restarted``, robot ``base``). Compact
summaries (``sx/<robot>/compact/<source>``, sent over a fallback link) are kept as previews,
republished at ``sx/base/compact/<robot>/<source>`` and shown to the operator as info alerts
``preview.<kind>`` (not kept among the faults).
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass
from pathlib import Path

from google.protobuf.message import Message

from sextant import schemas
from sextant.deploy import compact
from sextant.schemas import Ack, Alert, ClockProbe, RecordEnvelope, ServiceHealth, Severity
from sextant.services.basestation.inbox import Inbox, Verdict, corrected_stamp_ns
from sextant.services.bus import streams as st
from sextant.services.bus.clock import ClockOffsetEstimator, describe_offset, probe_result
from sextant.services.bus.session import Received
from sextant.services.bus.shell import ServiceContext

MAX_RECORD_BYTES = 1 << 20
"""Largest record payload the base stores (a camera frame is a stream, never a record)."""

log = logging.getLogger(__name__)


@dataclass
class BasestationConfig:
    inbox: Path | None = None
    """SQLite inbox; default ``<data_dir>/base-inbox.db``."""
    probe_period_s: float = 2.0
    clock_alert_s: float = 1.0
    """A robot clock further off than this raises an alert (the records are corrected either way)."""
    link_alert_s: float = 1.0
    """A robot's health reports arriving this late (median of the last few) raise ``link.degraded``."""

    def validate(self) -> None:
        if self.probe_period_s <= 0:
            raise ValueError("probe_period_s: must be positive")
        if self.link_alert_s <= 0:
            raise ValueError("link_alert_s: must be positive")


class LinkWatch:
    """Whether a robot's link is degraded, from how late its services' health reports arrive.

    Lateness is the base's clock at arrival minus the report's stamp corrected by the sending service's
    measured clock offset: transit time, whatever the robot's clock says. The median of the last
    ``window`` reports over ``alert_s`` is a degraded link (30 % loss and 300 ms delay make TCP's
    retransmissions take seconds; a link of a few hundred bit/s queues them); below half of it, recovered.
    Pure: no clock, no bus.
    """

    def __init__(self, alert_s: float, window: int = 8) -> None:
        self.alert_s = alert_s
        self.window = window
        self.late_s: dict[str, list[float]] = {}
        self.degraded: set[str] = set()

    def add(self, robot: str, late_s: float) -> str | None:
        """Record one report's lateness; ``"degraded"`` or ``"recovered"`` when the state changes."""
        recent = self.late_s.setdefault(robot, [])
        recent.append(late_s)
        del recent[: -self.window]
        if len(recent) < self.window // 2:
            return None
        median = sorted(recent)[len(recent) // 2]
        if robot not in self.degraded and median > self.alert_s:
            self.degraded.add(robot)
            return "degraded"
        if robot in self.degraded and median < self.alert_s / 2:
            self.degraded.discard(robot)
            return "recovered"
        return None

    def median_s(self, robot: str) -> float:
        recent = sorted(self.late_s.get(robot, [0.0]))
        return recent[len(recent) // 2]


class Basestation:
    def __init__(self, ctx: ServiceContext, config: BasestationConfig) -> None:
        self.ctx = ctx
        self.config = config
        self.inbox = Inbox(config.inbox or ctx.service.data_dir / "base-inbox.db")
        self.clocks: dict[tuple[str, str], ClockOffsetEstimator] = {}
        self.alive: set[tuple[str, str]] = set()
        self._alerted: set[tuple[str, str]] = set()
        self._probe_now = threading.Event()
        self._lock = threading.Lock()
        self._envelopes: queue.Queue[RecordEnvelope] = queue.Queue()
        self._presence: queue.Queue[tuple[str, str, bool]] = queue.Queue()
        self._lost: set[tuple[str, str]] = set()
        self.links = LinkWatch(config.link_alert_s)

    def start(self) -> None:
        bus = self.ctx.bus
        self._report_restart()
        bus.subscribe(f"{st.PREFIX}/*/rec/*", self.on_envelope, RecordEnvelope, st.ENVELOPE.qos)
        bus.subscribe(f"{st.PREFIX}/*/health", self.on_health, ServiceHealth, st.STATUS)
        bus.subscribe_raw(f"{st.PREFIX}/*/compact/*", self.on_summary, compact.COMPACT)
        bus.subscribe(f"{st.PREFIX}/*/fault/*", self.on_fault, Alert, st.ACK.qos)
        liveliness = bus.session.liveliness()
        self._alive_sub = liveliness.declare_subscriber(f"{st.ALIVE}/**", self._on_alive, history=True)
        self._threads = [
            threading.Thread(target=loop, name=name, daemon=True)
            for loop, name in (
                (self._probe_loop, "probes"),
                (self._records_loop, "records"),
                (self._presence_loop, "presence"),
            )
        ]
        for thread in self._threads:
            thread.start()

    def close(self) -> None:
        """Stop the loops before the inbox closes under them."""
        self.ctx.stop.set()
        self._alive_sub.undeclare()
        self._probe_now.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self.inbox.close()

    # -- presence and clocks -----------------------------------------------------------------------

    def _on_alive(self, sample) -> None:  # Zenoh thread: only bookkeeping, no Zenoh calls
        parts = str(sample.key_expr).split("/")
        if len(parts) != 4 or parts[2] == st.BASE:
            return
        who = (parts[2], parts[3])
        with self._lock:
            if sample.kind == sample.kind.PUT:
                self.alive.add(who)
            else:
                self.alive.discard(who)
        self._presence.put((*who, sample.kind == sample.kind.PUT))
        self._probe_now.set()

    def _presence_loop(self) -> None:
        """Tell the operator when a robot service leaves the bus (killed, link cut) and comes back."""
        while not self.ctx.stop.is_set():
            try:
                robot, service, present = self._presence.get(timeout=0.5)
            except queue.Empty:
                continue
            if not present:
                self._lost.add((robot, service))
                self.alert(
                    robot, "presence.lost", f"{robot}/{service} left the bus", Severity.SEVERITY_WARNING
                )
            elif (robot, service) in self._lost:
                self._lost.discard((robot, service))
                self.alert(robot, "presence.back", f"{robot}/{service} is back", Severity.SEVERITY_INFO)

    def alert(self, robot: str, code: str, text: str, severity: int, source: str = "basestation") -> None:
        """An alert for the operator about ``robot``, kept in the inbox's faults."""
        alert = Alert(severity=severity, code=code, text=text, source=source)  # type: ignore[arg-type]
        alert.header.stamp_ns = self.ctx.now_ns()
        alert.header.robot = robot
        self.inbox.add_fault(alert, self.ctx.now_ns())
        self._count(f"alerts_{code}")
        self.ctx.bus.put(st.base_record_key(robot, "alert"), alert, st.RECORD)

    def _report_restart(self) -> None:
        """An inbox that already holds records means the base station was down: say since when."""
        last_ns = self.inbox.last_received_ns()
        if last_ns is None:
            return
        down_s = (self.ctx.now_ns() - last_ns) / 1e9
        text = f"base station restarted; its last record was stored {down_s:.1f} s ago"
        log.warning(text)
        self.alert(st.BASE, "base.restarted", text, Severity.SEVERITY_WARNING)

    def on_health(self, key: str, msg: Message) -> None:
        """A robot service's health report: how late it came tells how the robot's link is."""
        assert isinstance(msg, ServiceHealth)
        robot = key.split("/")[1]
        with self._lock:
            clock = self.clocks.get((robot, msg.service))
            best = clock.best if clock else None
        if robot == st.BASE or best is None or not msg.header.stamp_ns:
            return
        late_s = (self.ctx.now_ns() - (msg.header.stamp_ns - best.offset_ns)) / 1e9
        change = self.links.add(robot, late_s)
        if change == "degraded":
            text = f"link to {robot} degraded: its reports arrive {self.links.median_s(robot):.1f} s late"
            self.alert(robot, "link.degraded", text, Severity.SEVERITY_WARNING)
        elif change == "recovered":
            text = f"link to {robot} recovered: reports {self.links.median_s(robot):.2f} s late"
            self.alert(robot, "link.recovered", text, Severity.SEVERITY_INFO)

    def _probe_loop(self) -> None:
        while not self.ctx.stop.is_set():
            self._probe_now.wait(self.config.probe_period_s)
            self._probe_now.clear()
            with self._lock:
                targets = sorted(self.alive)
            for robot, service in targets:
                self.probe(robot, service)

    def probe(self, robot: str, service: str) -> None:
        probe = ClockProbe(t1_base_tx_ns=self.ctx.now_ns())
        probe.header.robot = st.BASE
        replies = self.ctx.bus.session.get(
            st.clock_key(robot, service), payload=probe.SerializeToString(), timeout=1.0
        )
        for reply in replies:
            t4 = self.ctx.now_ns()
            if reply.ok is None:
                continue
            answer = ClockProbe()
            answer.ParseFromString(reply.ok.payload.to_bytes())
            sample = probe_result(answer, t4)
            with self._lock:
                self.clocks.setdefault((robot, service), ClockOffsetEstimator()).add(sample)
            self._check_offset(robot, service, sample.offset_ns)

    def _check_offset(self, robot: str, service: str, offset_ns: int) -> None:
        if abs(offset_ns) < self.config.clock_alert_s * 1e9 or (robot, service) in self._alerted:
            return
        self._alerted.add((robot, service))
        text = f"clock of {robot}/{service} is {describe_offset(offset_ns)} off; its stamps are corrected"
        log.warning(text)
        self.alert(robot, "clock.offset", text, Severity.SEVERITY_WARNING)

    # -- records -----------------------------------------------------------------------------------

    def on_envelope(self, key: str, msg: Message) -> None:
        """Bus thread: check and queue the envelope; the records thread stores them in batches."""
        assert isinstance(msg, RecordEnvelope)
        problem = envelope_problem(key, msg)
        if problem:
            self._count("records_refused")
            log.warning("refused a record on %s: %s", key, problem)
            return
        self._envelopes.put(msg)

    def on_summary(self, rx: Received) -> None:
        """A compact summary (fallback link): kept once as a preview and shown to the operator."""
        _prefix, robot, _compact, source = rx.key.split("/")
        try:
            summary = compact.decode(rx.payload)
        except ValueError as exc:
            self._count("summaries_refused")
            log.warning("refused a summary on %s: %s", rx.key, exc)
            return
        if self.inbox.add_summary(robot, source, summary, rx.payload, self.ctx.now_ns()):
            self._count("summaries_stored")
            key = f"{st.PREFIX}/{st.BASE}/compact/{robot}/{source}"
            self.ctx.bus.put_raw(key, rx.payload, "compact", compact.COMPACT)
            self._show_preview(robot, source, summary)

    def _show_preview(self, robot: str, source: str, summary: compact.Summary) -> None:
        """Tell the operator's page (and any alert reader) of a summary: an info alert ``preview.<kind>``,
        not kept among the faults; the full record follows once the broad link is back."""
        alert = Alert(severity=Severity.SEVERITY_INFO, code=f"preview.{summary.stream}",
                      text=preview_text(summary), source=source)  # fmt: skip
        alert.header.stamp_ns = self.ctx.now_ns()
        alert.header.robot = robot
        self.ctx.bus.put(st.base_record_key(robot, "alert"), alert, st.RECORD)

    def on_fault(self, key: str, msg: Message) -> None:
        """A fault a robot service reports outside its outbox (its disk is full)."""
        assert isinstance(msg, Alert)
        robot = key.split("/")[1]
        if msg.header.robot != robot:
            self._count("faults_refused")
            log.warning("refused a fault on %s naming robot %r", key, msg.header.robot)
            return
        self.alert(robot, msg.code or "fault", msg.text, msg.severity, msg.source or key.split("/")[3])

    def _records_loop(self) -> None:
        while not self.ctx.stop.is_set():
            try:
                batch = [self._envelopes.get(timeout=0.2)]
            except queue.Empty:
                continue
            while len(batch) < 512:
                try:
                    batch.append(self._envelopes.get_nowait())
                except queue.Empty:
                    break
            self.store(batch)

    def store(self, batch: list[RecordEnvelope]) -> None:
        """Store what can be stored in one transaction, then acknowledge each sequence once."""
        accepted: list[tuple[RecordEnvelope, int]] = []
        for env in batch:
            with self._lock:
                clock = self.clocks.get((env.header.robot, env.source))
                best = clock.best if clock else None
            if best is None:  # not acknowledged: the robot sends it again once its clock is known
                self._count("waiting_for_clock")
                with self._lock:
                    self.alive.add((env.header.robot, env.source))
                self._probe_now.set()
                continue
            accepted.append((env, best.offset_ns))
        results = self.inbox.accept_batch(accepted, self.ctx.now_ns())
        acks: dict[tuple[str, str, str], int] = {}
        for (env, offset_ns), (verdict, upto) in zip(accepted, results, strict=True):
            self._count(f"records_{verdict.value}")
            acks[env.header.robot, env.source, env.epoch] = upto
            if verdict is Verdict.STORED:
                self._republish(env, offset_ns)
        for (robot, source, epoch), upto in acks.items():
            ack = Ack(robot=robot, source=source, epoch=epoch, upto_seq=upto)
            ack.header.stamp_ns = self.ctx.now_ns()
            self.ctx.bus.put(st.ack_key(robot, source), ack, st.ACK.qos)

    def _count(self, name: str) -> None:
        self.ctx.counters[name] = self.ctx.counters.get(name, 0) + 1

    def _republish(self, env: RecordEnvelope, offset_ns: int) -> None:
        try:
            record = schemas.message_type(env.type_name)()
            record.ParseFromString(env.payload)
        except Exception as exc:  # stored anyway; only the live view misses it
            log.warning("record %s/%s #%d undecodable: %s", env.header.robot, env.source, env.header.seq, exc)
            return
        record.header.stamp_ns = corrected_stamp_ns(env.header.stamp_ns, offset_ns)
        self.ctx.bus.put_raw(
            st.base_record_key(env.header.robot, env.stream),
            record.SerializeToString(),
            env.type_name,
            st.RECORD,
        )


def preview_text(summary: compact.Summary) -> str:
    """What the operator reads of a compact summary (record ``seq`` of its source)."""
    f = summary.fields
    if summary.stream == "detection":
        x, y, _z = f["position_m"]
        what = f"detection {f['id']} at ({x:.1f}, {y:.1f}) m, confidence {f['confidence']:.2f}"
    elif summary.stream == "mark":
        verdict = "marked" if f["marked"] else "not marked"
        what = f"point {f['point_id']} {verdict} at ({f['mark_m'][0]:.3f}, {f['mark_m'][1]:.3f}) m"
    else:
        severity = Severity.DESCRIPTOR.values_by_number.get(f["severity"])
        what = f"alert {f['code']} ({severity.name.removeprefix('SEVERITY_').lower() if severity else '?'})"
    return f"over the fallback radio: {what} (record {summary.seq}; the full record follows)"


def envelope_problem(key: str, env: RecordEnvelope) -> str | None:
    """Why the envelope received on ``key`` must not be stored, or None."""
    robot, source = key.split("/")[1], key.split("/")[3]
    if env.header.robot != robot or env.source != source:
        return f"it names {env.header.robot}/{env.source}, the key {robot}/{source}"
    stream = st.STREAMS.get(env.stream)
    if stream is None or not stream.record:
        return f"{env.stream!r} is not a record stream"
    if env.type_name != schemas.type_name(stream.type):
        return f"a {env.stream} record is a {schemas.type_name(stream.type)}, not {env.type_name!r}"
    if len(env.payload) > MAX_RECORD_BYTES:
        return f"its payload of {len(env.payload)} B is over {MAX_RECORD_BYTES} B"
    if not env.epoch or env.header.seq <= 0:
        return "it has no epoch or sequence number"
    try:
        stream.type().ParseFromString(env.payload)
    except Exception as exc:  # protobuf's DecodeError, or worse
        return f"its payload is not a {env.stream} record ({exc})"
    return None


def run(ctx: ServiceContext) -> None:
    base = Basestation(ctx, ctx.table(BasestationConfig))
    base.start()
    try:
        ctx.stop.wait()
    finally:
        base.close()
