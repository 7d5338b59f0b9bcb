"""Bus benchmarks across two processes on loopback: latency of a small message and of a 361-beam
laser scan, messages per second, and durable records per second through the outbox.

    python benchmarks/bus.py [--json OUT]

Latency is one way, measured with the shared system clock of the two processes (same host).
"""

from __future__ import annotations

import argparse
import json
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sextant.paths import git_commit
from sextant.schemas import Alert, LaserScan, ServiceHealth
from sextant.services.bus import streams as st
from sextant.services.bus.outbox import Outbox, OutboxSender
from sextant.services.bus.session import Bus, BusConfig

ROOT = Path(__file__).resolve().parent.parent
LATENCY_QOS = st.Qos(priority="DATA_HIGH", express=True, drop=False, queue=100_000)
THROUGHPUT_QOS = st.Qos(priority="DATA", drop=False, queue=100_000)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def small_message() -> ServiceHealth:
    msg = ServiceHealth(service="bench", state="x" * 60)  # ~100 bytes with the header
    return msg


def scan_message() -> LaserScan:
    scan = LaserScan(angle_min_rad=-np.pi / 2, angle_increment_rad=np.pi / 360, beam_width_rad=0.0157)
    scan.ranges_m.extend(np.random.default_rng(1).uniform(0.5, 30, 361).tolist())
    scan.intensities.extend([1.0] * 361)
    scan.interlace_phase.extend([i % 2 for i in range(361)])
    scan.beam_time_offset_us.extend([int(i * 37) for i in range(361)])
    return scan


def subscriber(port: int, key: str, count: int, timeout_s: float) -> None:
    """Child process: receive ``count`` messages on ``key``, print latencies and rate as JSON."""
    latencies: list[int] = []
    first_last = [0.0, 0.0]
    with Bus.open(BusConfig(port=port), "bench", "sub") as bus:

        def on_message(_key, msg):
            now = time.time_ns()
            latencies.append(now - msg.header.stamp_ns)
            if len(latencies) == 1:
                first_last[0] = time.perf_counter()
            first_last[1] = time.perf_counter()

        bus.subscribe(key, on_message, qos=THROUGHPUT_QOS)
        print("ready", flush=True)
        deadline = time.monotonic() + timeout_s
        while len(latencies) < count and time.monotonic() < deadline:
            time.sleep(0.01)
    span = max(first_last[1] - first_last[0], 1e-9)
    print(
        json.dumps(
            {"received": len(latencies), "latencies_ns": latencies, "rate_per_s": len(latencies) / span}
        )
    )


def run_phase(port: int, key: str, make, count: int, rate_hz: float | None) -> dict:
    child = subprocess.Popen(
        [sys.executable, __file__, "--role", "sub", "--port", str(port), "--key", key, "--count", str(count)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "ready"
    with Bus.open(BusConfig(port=port), "bench", "pub") as bus:
        msg = make()
        warm = time.monotonic() + 2.0
        while time.monotonic() < warm:  # until the route is up; the child counts from its first sample
            msg.header.stamp_ns = time.time_ns()
            bus.put(key + "/warmup", msg, THROUGHPUT_QOS)
            time.sleep(0.01)
        period = 1.0 / rate_hz if rate_hz else 0.0
        next_t = time.perf_counter()
        for _ in range(count):
            if period:
                next_t += period
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)  # not a busy wait: on 2 cores it would starve the receiver
            msg.header.stamp_ns = time.time_ns()
            bus.put(key, msg, LATENCY_QOS if period else THROUGHPUT_QOS)
        out, _ = child.communicate(timeout=120)
    result = json.loads(out.strip().splitlines()[-1])
    lat = np.array(result.pop("latencies_ns")) / 1e6
    result.update(
        sent=count,
        bytes=len(msg.SerializeToString()),
        p50_ms=float(np.percentile(lat, 50)) if lat.size else None,
        p99_ms=float(np.percentile(lat, 99)) if lat.size else None,
    )
    return result


def outbox_rates(count: int) -> dict:
    """Durable appends per second, and records per second delivered to a running base station."""
    with tempfile.TemporaryDirectory() as tmp:
        box = Outbox(Path(tmp) / "append.db", "r1", "bench")
        alert = Alert(code="bench", text="x" * 50)
        t0 = time.perf_counter()
        for _ in range(count):
            alert.header.stamp_ns = time.time_ns()
            box.append("alert", alert)
        append_rate = count / (time.perf_counter() - t0)
        box.close()

        port = free_port()
        config = Path(tmp) / "base.toml"
        config.write_text(
            f'[bus]\nport = {port}\n[service]\ndata_dir = "{tmp}"\n[basestation]\nprobe_period_s = 0.5\n'
        )
        base = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sextant",
                "run",
                "basestation",
                "--robot",
                "base",
                "--config",
                str(config),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            with Bus.open(BusConfig(port=port), "r1", "bench") as bus:
                from sextant.services.bus import clock

                q = bus.session.declare_queryable(
                    st.clock_key("r1", "bench"), lambda q: clock.answer_probe(q, bus.now_ns)
                )
                box = Outbox(Path(tmp) / "send.db", "r1", "bench")
                for _ in range(count):
                    alert.header.stamp_ns = time.time_ns()
                    box.append("alert", alert)
                sender = OutboxSender(bus, box, retransmit_s=1.0)
                time.sleep(3.0)  # the base is up and has this robot's clock
                t0 = time.perf_counter()
                sender.start()
                while box.count():
                    time.sleep(0.002)
                delivered_rate = count / (time.perf_counter() - t0)
                sender.stop()
                q.undeclare()
                box.close()
        finally:
            base.terminate()
            base.wait()
    return {"durable_appends_per_s": append_rate, "delivered_acked_per_s": delivered_rate, "records": count}


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--role", default="main", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--key", help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "sub":
        subscriber(args.port, args.key, args.count, timeout_s=60)
        return 0

    t0 = time.time()
    rows = {
        "latency small (100 B, 1 kHz)": run_phase(free_port(), "sx/bench/small", small_message, 5000, 1000.0),
        "latency scan (361 beams, 75 Hz)": run_phase(free_port(), "sx/bench/scan", scan_message, 1500, 75.0),
        "throughput small (flat out)": run_phase(free_port(), "sx/bench/flat", small_message, 50_000, None),
    }
    outbox = outbox_rates(5000)
    print(f"{'case':34} {'bytes':>6} {'recv/sent':>12} {'p50 ms':>8} {'p99 ms':>8} {'msg/s':>9}")
    for name, r in rows.items():
        print(
            f"{name:34} {r['bytes']:6d} {r['received']:>5}/{r['sent']:<6} "
            f"{r['p50_ms']:8.3f} {r['p99_ms']:8.3f} {r['rate_per_s']:9.0f}"
        )
    print(f"outbox durable appends/s {outbox['durable_appends_per_s']:.0f}, "
          f"delivered and acknowledged/s {outbox['delivered_acked_per_s']:.0f}")  # fmt: skip
    if args.json:
        conditions = {
            "machine": platform.platform(),
            "python": platform.python_version(),
            "wall_clock_s": time.time() - t0,
            "git_commit": git_commit(),
        }
        args.json.write_text(json.dumps({"bus": rows, "outbox": outbox, "conditions": conditions}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
