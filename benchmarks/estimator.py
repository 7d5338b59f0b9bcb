"""Hall estimator benchmark: per-scan update latency, sustained scans per second, memory over a long run.

    python benchmarks/estimator.py [--scans 3000] [--seed 0] [--json OUT]
    python benchmarks/estimator.py --hours 4.5 --scan-rate-hz 20 --window-min 30 --json OUT
    python benchmarks/estimator.py --global-init 1000,1001,1002 --poses 10 [--turn] --json OUT

The simulated robot (full default hall, 361-beam LMS 291 scans, full given map) drives laps of a
closed route through the hall's free space (out along one lane, back along another 4 m beside it,
each at least ``ROUTE_CLEARANCE_M`` from anything in the world), steered by pure pursuit on the pose
the estimator publishes, as a mission would; only the estimator's ``handle`` calls are timed (the
simulator runs between them). (Until 2026-12-13 it drove an open S-curve that reached the hall's end
wall after 4.5 minutes and pushed against it for the rest of the run, wheels slipping: the long-run
figures of that route are of a robot standing at a wall with creeping odometry.)
Latency per scan is the time of the call that processed it (feature extraction, factors, smoother
update, marginal covariance, pose output); ``cpu_ms`` is the CPU time of the same calls, which a
loaded machine inflates less (the 1-minute load average is recorded beside them). Memory is the
process RSS sampled along the run; a 4.5 h mission is 162 000 scans at 10 Hz (``--scans 162000``)
or 324 000 at 20 Hz (``--hours 4.5 --scan-rate-hz 20``), replayed as fast as the machine allows.
``--window-min`` reports every so many simulated minutes: RSS, per-scan CPU and latency p50/p99, the
position error of the published pose against the simulator's truth (the benchmark is the evaluator;
the estimator never sees the truth), the laps driven and the true travel, printed as it goes and
written to the JSON each time. ``--diagnose`` adds the range-bias variable (value, marginal sigma,
the simulated device's truth) and the measurements per scan by kind; ``--set KEY=VALUE`` changes an
``[estimator]`` setting.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from sextant.drivers.sim.robot import SimConfig, SimRobot
from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.schemas import Header, InitialPose, VelocityCommand
from sextant.services.estimator.core import EstimatorConfig, EstimatorCore
from sextant.services.estimator.globalinit import GlobalInitConfig, GlobalSearch, Rays, movable_walls
from sextant.services.estimator.laser import Mount, OdomTrack, scan_beams
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import wrap_angle
from sextant.world.map import read_dxf

NS = 1_000_000_000
ROUTE_CLEARANCE_M = 2.0
LOOKAHEAD_M = 1.5
SPEED_MPS = 0.5
MAX_TURN_RADPS = 0.8


def lane_loop(segments, bounds_m: tuple[float, float, float, float], spacing_m: float = 4.0) -> np.ndarray:
    """A closed route, sampled every 0.25 m: along a lane over most of the hall's length and back along
    the lane ``spacing_m`` beside it; the lanes nearest the middle whose every sample keeps
    ``ROUTE_CLEARANCE_M`` from the world's segments (walls, pillars, material, leaned objects)."""
    x0, y0, x1, y1 = bounds_m
    xa, xb = x0 + 0.15 * (x1 - x0), x1 - 0.15 * (x1 - x0)
    surface = cKDTree(_densify(np.stack([segments.p1, segments.p2], 1), 0.1))
    for yc in sorted(np.arange(y0 + 5.0, y1 - 5.0 - spacing_m, 0.5), key=lambda v: abs(v - 0.5 * (y0 + y1))):
        corners = np.array([[xa, yc], [xb, yc], [xb, yc + spacing_m], [xa, yc + spacing_m], [xa, yc]])
        pts = _densify(np.stack([corners[:-1], corners[1:]], 1), 0.25)
        if surface.query(pts)[0].min() > ROUTE_CLEARANCE_M:
            return pts
    raise ValueError(f"no lane pair {spacing_m} m apart clear by {ROUTE_CLEARANCE_M} m in the hall")


def _densify(segs: np.ndarray, step_m: float) -> np.ndarray:
    """Points every ``step_m`` along segments (n, 2, 2), each segment's end left to the next."""
    out = []
    for a, b in segs:
        k = max(1, math.ceil(float(np.hypot(*(b - a))) / step_m))
        out.append(a + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * (b - a))
    return np.concatenate(out)


def _length_m(route: np.ndarray) -> float:
    """The length of a closed route."""
    return float(np.hypot(*np.diff(route, axis=0, append=route[:1]).T).sum())


class PurePursuit:
    """Follows a closed route from the estimated pose: aims at the route point ``LOOKAHEAD_M`` ahead."""

    def __init__(self, route: np.ndarray) -> None:
        self.route, self.i, self.laps = route, 0, 0
        self.step = max(1, round(LOOKAHEAD_M / float(np.hypot(*(route[1] - route[0])))))

    def command(self, pose: tuple[float, float, float]) -> VelocityCommand:
        n = len(self.route)
        ahead = (self.i + np.arange(4 * self.step)) % n  # the nearest route point, searched forward only
        nearest = int(ahead[np.argmin(np.hypot(*(self.route[ahead] - pose[:2]).T))])
        self.laps += nearest < self.i and self.i - nearest > n // 2
        self.i = nearest
        tx, ty = self.route[(nearest + self.step) % n]
        alpha = float(wrap_angle(math.atan2(ty - pose[1], tx - pose[0]) - pose[2]))
        curvature = 2.0 * math.sin(alpha) / LOOKAHEAD_M
        turn = float(np.clip(SPEED_MPS * curvature, -MAX_TURN_RADPS, MAX_TURN_RADPS))
        return VelocityCommand(linear_mps=SPEED_MPS * max(math.cos(alpha), 0.2), angular_radps=turn)


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 1e6


def _window(scans: int, sim_s: float, lat: np.ndarray, cpu: np.ndarray, err: np.ndarray) -> dict:
    """One report window: what the scans in it cost and how far the published pose was off.

    ``err`` rows: position error (m), then the signed x, y (m) and heading (rad) errors.
    """
    lat_ms, cpu_ms, err_mm = np.array(lat) * 1000, np.array(cpu) * 1000, np.array(err[:, 0]) * 1000
    signed = err[:, 1:].mean(0) if len(err) else np.full(3, np.nan)
    return {
        "scans": scans,
        "sim_hours": sim_s / 3600,
        "rss_mb": rss_mb(),
        "cpu_ms_p50": float(np.percentile(cpu_ms, 50)),
        "cpu_ms_p99": float(np.percentile(cpu_ms, 99)),
        "latency_ms_p50": float(np.percentile(lat_ms, 50)),
        "latency_ms_p99": float(np.percentile(lat_ms, 99)),
        "error_mm_mean": float(err_mm.mean()) if len(err_mm) else float("nan"),
        "error_mm_max": float(err_mm.max()) if len(err_mm) else float("nan"),
        "error_mm_mean_x": float(signed[0] * 1000),
        "error_mm_mean_y": float(signed[1] * 1000),
        "heading_error_deg_mean": float(math.degrees(signed[2])),
        "load_average_1min": os.getloadavg()[0],
        "wall_s": time.monotonic(),
    }


def _ring(buf: np.ndarray, start: int, end: int) -> np.ndarray:
    """Entries start..end of a ring buffer (the newest ``len(buf)`` rows at most)."""
    idx = np.arange(max(start, end - len(buf)), end) % len(buf)
    return buf[idx]


def _print_window(w: dict) -> None:
    print(
        f"{w['sim_hours']:6.2f} h {w['scans']:>8} scans  RSS {w['rss_mb']:7.1f} MB"
        f"  cpu p50 {w['cpu_ms_p50']:6.2f} p99 {w['cpu_ms_p99']:6.2f} ms"
        f"  lat p50 {w['latency_ms_p50']:6.2f} p99 {w['latency_ms_p99']:6.2f} ms"
        f"  err mean {w['error_mm_mean']:7.1f} max {w['error_mm_max']:7.1f} mm"
        f" (x {w['error_mm_mean_x']:+6.1f} y {w['error_mm_mean_y']:+6.1f} mm"
        f" yaw {w['heading_error_deg_mean']:+6.3f} deg)  laps {w.get('laps', 0)}"
        f" travel {w.get('true_travel_m', 0.0):.0f} m  load {w['load_average_1min']:.1f}",
        flush=True,
    )
    d = w.get("diagnostics")
    if d:
        print(
            f"         bias c {np.round(np.array(d['bias_c_m']) * 1000, 1)} mm"
            f" sigma {np.round(np.array(d['bias_sigma_m']) * 1000, 2)} mm"
            f" truth {np.round(np.array(d['bias_truth_c_m']) * 1000, 1)} mm"
            f"  per scan {d['kinds_per_scan']} rejected {d['rejected_per_scan']:.2f}",
            flush=True,
        )


def _bias_truth(robot: SimRobot) -> list[float]:
    """The simulated laser's systematic range error fitted as c0 + c1 cos(theta) + c2 sin(theta)."""
    theta = robot.laser.beam_angles_rad
    basis = np.stack([np.ones_like(theta), np.cos(theta), np.sin(theta)], 1)
    return np.linalg.lstsq(basis, robot.laser.systematic_error_m, rcond=None)[0].tolist()


class Diagnostics:
    """What the estimator keeps, per window: its range-bias variable and the measurements it takes."""

    def __init__(self, core: EstimatorCore, robot: SimRobot) -> None:
        self.core, self.truth = core, _bias_truth(robot)
        core.keep_reports = True
        self.kinds: dict[str, int] = {}
        self.rejected = self.scans = 0

    def take_reports(self) -> None:
        for r in self.core.reports:
            for kind, k in r.kinds.items():
                self.kinds[kind] = self.kinds.get(kind, 0) + k
            self.rejected += r.rejected
            self.scans += 1
        self.core.reports.clear()

    def window(self) -> dict:
        graph = self.core._graph  # the benchmark is the evaluator: it may look inside
        bias, sigma = [float("nan")] * 3, [float("nan")] * 3
        if graph is not None and graph.bias_key is not None:
            bias = graph.bias.tolist()
            cov = np.asarray(graph.smoother.marginalCovariance(graph.bias_key))
            sigma = np.sqrt(np.diag(cov)).tolist()
        n = max(self.scans, 1)
        out = {
            "bias_c_m": bias,
            "bias_sigma_m": sigma,
            "bias_truth_c_m": self.truth,
            "kinds_per_scan": {k: round(v / n, 2) for k, v in sorted(self.kinds.items())},
            "rejected_per_scan": self.rejected / n,
        }
        self.kinds, self.rejected, self.scans = {}, 0, 0
        return out


def run(
    scans: int,
    seed: int,
    scan_rate_hz: float = 10.0,
    window_s: float = 0.0,
    on_window: Callable[[list[dict]], None] | None = None,
    estimator: EstimatorConfig | None = None,
    diagnose: bool = False,
) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        venue = Path(tmp)
        write_venue(venue, make_hall(seed=seed))
        model = MapModel.from_world(read_dxf(venue / "map.dxf"))
        route = lane_loop(read_dxf(venue / "world.dxf").laser_segments(), model.bounds_m)
        start = [float(route[0, 0]), float(route[0, 1]), 0.0]  # the route starts along +x
        config = SimConfig(venue=venue, seed=seed, start=start, scan_rate_hz=scan_rate_hz)
        robot = SimRobot(config, "r1", 0)
    core = EstimatorCore("r1", model, estimator)
    diag = Diagnostics(core, robot) if diagnose else None
    init = InitialPose(header=Header(stamp_ns=0), x_m=start[0], y_m=start[1], yaw_rad=start[2])
    init.covariance.extend(np.diag([0.01, 0.01, 0.001]).ravel().tolist())
    core.handle("sx/r1/initial_pose", init)
    # Filled in place (every page touched now), so the benchmark's own records do not grow the RSS.
    latency, cpu, n = np.full(scans + 64, np.nan), np.full(scans + 64, np.nan), 0
    memory: list[tuple[int, float]] = []
    busy_s, i = 0.0, 0
    windows: list[dict] = []
    # window buffers are slices of preallocated arrays too (lists of floats would grow the RSS)
    err, n_err, w_scan, w_err, w_next = np.full((scans + 64, 4), np.nan), 0, 0, 0, window_s
    poses: dict[int, tuple[float, float, float]] = {}
    driver, estimate = PurePursuit(route), (start[0], start[1], start[2])
    travel_m, last_xy = 0.0, (start[0], start[1])
    while core.scans_processed < scans:
        robot.command(driver.command(estimate))
        i += 1
        for stream, msg in robot.advance(robot.stamp_ns + NS // 10):
            if stream == "truth":
                travel_m += math.dist(last_xy, (msg.x_m, msg.y_m))
                last_xy = (msg.x_m, msg.y_m)
            if stream == "truth" and window_s:
                est = poses.pop(msg.header.stamp_ns, None)  # the pose published for this instant
                if est is not None:
                    dx, dy = est[0] - msg.x_m, est[1] - msg.y_m
                    err[n_err % len(err)] = (math.hypot(dx, dy), dx, dy, wrap_angle(est[2] - msg.yaw_rad))
                    n_err += 1
                continue
            if stream not in ("odom", "scan"):
                continue
            before = core.scans_processed
            t0, c0 = time.perf_counter(), time.thread_time()
            outputs = core.handle(f"sx/r1/{stream}", msg)
            dt = time.perf_counter() - t0
            busy_s += dt
            for out in outputs:
                estimate = (out.msg.x_m, out.msg.y_m, out.msg.yaw_rad)
                poses = {out.msg.header.stamp_ns: estimate}
            if core.scans_processed > before:
                latency[n], cpu[n] = dt, time.thread_time() - c0
                n += 1
                if core.scans_processed % 250 == 0:
                    memory.append((core.scans_processed, rss_mb()))
            if diag:
                diag.take_reports()
        sim_s = robot.stamp_ns / NS
        if window_s and sim_s >= w_next and n > w_scan:
            window = _window(n, sim_s, latency[w_scan:n], cpu[w_scan:n], _ring(err, w_err, n_err))
            if diag:
                window["diagnostics"] = diag.window()
            window.update(laps=driver.laps, true_travel_m=travel_m, true_xy_m=list(last_xy))
            windows.append(window)
            w_scan, w_err, w_next = n, n_err, w_next + window_s
            if on_window:
                on_window(windows)
    if window_s and n > w_scan:
        windows.append(
            _window(n, robot.stamp_ns / NS, latency[w_scan:n], cpu[w_scan:n], _ring(err, w_err, n_err))
        )
    lat_ms = latency[:n] * 1000
    cpu_ms = cpu[:n] * 1000
    mem = np.array(memory) if memory else np.zeros((0, 2))
    slope = float(np.polyfit(mem[:, 0], mem[:, 1], 1)[0] * 1000) if len(mem) > 3 else float("nan")
    return {
        "scans": n,
        "beams_per_scan": 361,
        "map": {
            "wall_lines": len(model.walls),
            "pillars": len(model.pillars),
            "grid_points": len(model.grid_m),
        },
        "latency_ms": {
            "p50": float(np.percentile(lat_ms, 50)),
            "p99": float(np.percentile(lat_ms, 99)),
            "max": float(lat_ms.max()),
        },
        "cpu_ms": {
            "p50": float(np.percentile(cpu_ms, 50)),
            "p99": float(np.percentile(cpu_ms, 99)),
            "max": float(cpu_ms.max()),
        },
        "scans_per_s": n / busy_s,
        "scans_per_cpu_s": n / max(float(cpu_ms.sum()) / 1000, 1e-9),
        "load_average_1min": os.getloadavg()[0],
        "rss_mb": {
            "start": float(mem[0, 1]) if len(mem) else rss_mb(),
            "end": rss_mb(),
            "slope_mb_per_1000_scans": slope,
        },
        "scan_rate_hz": scan_rate_hz,
        "sim_hours": robot.stamp_ns / NS / 3600,
        "route": {"length_m": _length_m(route), "laps": driver.laps},
        "true_travel_m": travel_m,
        "windows": windows,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def _views(venue: Path, pose: np.ndarray, seed: int, turn: bool) -> Rays:
    """Scans of the simulated robot standing at ``pose`` (or turning in place from it), as rays."""
    robot = SimRobot(SimConfig(venue=venue, seed=seed, start=list(pose)), "r1", 0)
    odom, scans = OdomTrack(), []
    while robot.stamp_ns < (12.0 if turn else 0.3) * NS:
        if turn and robot.stamp_ns > 0.3 * NS:
            robot.command(VelocityCommand(linear_mps=0.0, angular_radps=0.6))
        for stream, msg in robot.advance(robot.stamp_ns + NS // 20):
            if stream == "odom":
                odom.add(msg)
            elif stream == "scan":
                scans.append(msg)
    chosen = ([s for s in scans if s.header.stamp_ns < 0.1 * NS] or scans[:1])[-1:]  # before any turn
    if turn:
        later = [s for s in scans if s.header.stamp_ns > chosen[0].header.stamp_ns]
        chosen += later[len(later) // 6 :: max(1, len(later) // 6)][:5]
    beams = [scan_beams(s, Mount(), odom, True) for s in chosen]
    return Rays.from_beams(beams, [odom.at(np.array([s.header.stamp_ns]))[0] for s in chosen])


def global_init(seeds: list[int], poses: int, turn: bool, min_clearance_m: float) -> dict:
    """Global initialisation from random true poses in generated halls (the truth: this evaluator only).

    Poses are uniform over the hall, at least ``min_clearance_m`` from anything in the world (walls,
    pillars, material, leaned objects); the map is the given one (CAD error, moved sliding walls).
    """
    rows, build_cpu = [], []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            venue = Path(tmp)
            write_venue(venue, make_hall(seed=seed))
            given = read_dxf(venue / "map.dxf")
            model = MapModel.from_world(given)
            c0 = time.process_time()
            search = GlobalSearch(model, movable=movable_walls(given, model))
            build_cpu.append(time.process_time() - c0)
            segs = read_dxf(venue / "world.dxf").laser_segments()
            rng = np.random.default_rng(seed)
            x0, y0, x1, y1 = search.field.bounds_m
            for k in range(poses):
                while True:
                    truth = np.array(
                        [rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-math.pi, math.pi)]
                    )
                    d = segs.p2 - segs.p1
                    t = np.clip(((truth[:2] - segs.p1) * d).sum(1) / np.maximum((d * d).sum(1), 1e-12), 0, 1)
                    if np.hypot(*(segs.p1 + t[:, None] * d - truth[:2]).T).min() > min_clearance_m:
                        break
                rays = _views(venue, truth, seed * 1000 + k, turn)
                result = search.search(rays)
                errs = [
                    (
                        math.dist((h.x_m, h.y_m), truth[:2]),
                        abs(math.degrees(wrap_angle(h.yaw_rad - truth[2]))),
                    )
                    for h in result.hypotheses
                ]
                rank = next((i for i, (m, deg) in enumerate(errs) if m < 0.2 and deg < 3.0), -1)
                rows.append(
                    {
                        "seed": seed,
                        "truth": truth.round(3).tolist(),
                        "beams": len(rays),
                        "hypotheses": len(result.hypotheses),
                        "truth_rank": rank,
                        "chosen": result.chosen is not None,
                        "chosen_right": result.chosen is not None and rank == 0,
                        "ambiguous": result.ambiguous,
                        "cpu_s": result.cpu_s,
                        "budget_hit": result.budget_hit,
                        "reason": result.reason,
                        # the best few: (m, deg) from the truth, score, m from the best, score sans through
                        "top": [
                            [
                                round(m, 3),
                                round(deg, 2),
                                round(h.score, 4),
                                round(
                                    math.dist(
                                        (h.x_m, h.y_m), (result.hypotheses[0].x_m, result.hypotheses[0].y_m)
                                    ),
                                    3,
                                ),
                                round(h.hit_score, 4),
                            ]
                            for (m, deg), h in zip(errs[:4], result.hypotheses[:4], strict=True)
                        ],
                    }
                )
                r = rows[-1]
                verdict = (
                    ("chosen right" if r["chosen_right"] else "chosen WRONG") if r["chosen"] else "not chosen"
                )
                print(
                    f"seed {seed} pose {k}: truth rank {rank:>2} of {r['hypotheses']:>2}, {verdict}"
                    f", {len(rays)} beams, {result.cpu_s:.2f} s CPU: {result.reason}",
                    flush=True,
                )
    cpu = np.array([r["cpu_s"] for r in rows])
    chosen = [r for r in rows if r["chosen"]]
    return {
        "poses": len(rows),
        "seeds": seeds,
        "turn_in_place": turn,
        "min_clearance_m": min_clearance_m,
        "truth_among_hypotheses": sum(r["truth_rank"] >= 0 for r in rows),
        "chosen": len(chosen),
        "chosen_right": sum(r["chosen_right"] for r in chosen),
        "chosen_wrong": sum(not r["chosen_right"] for r in chosen),
        "not_chosen": len(rows) - len(chosen),
        "budget_hit": sum(r["budget_hit"] for r in rows),
        "cpu_s": {"p50": float(np.median(cpu)), "max": float(cpu.max()), "mean": float(cpu.mean())},
        "field_build_cpu_s": {"mean": float(np.mean(build_cpu)), "max": float(np.max(build_cpu))},
        "load_average_1min": os.getloadavg()[0],
        "config": dataclasses.asdict(GlobalInitConfig()),
        "rows": rows,
    }


def _config(settings: list[str]) -> EstimatorConfig:
    """An estimator configuration from KEY=VALUE strings (values parsed as JSON, e.g. false, 0.5)."""
    fields = {f.name for f in dataclasses.fields(EstimatorConfig)}
    values = {}
    for item in settings:
        key, sep, raw = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"{item!r}: expected KEY=VALUE with KEY one of the [estimator] settings")
        try:
            values[key] = json.loads(raw)
        except json.JSONDecodeError:
            raise ValueError(f"{item!r}: the value is not a number, true/false or a quoted string") from None
    return EstimatorConfig(**values)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scans", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hours", type=float, help="simulated hours of scans (overrides --scans)")
    p.add_argument("--scan-rate-hz", type=float, default=10.0)
    p.add_argument("--window-min", type=float, default=0.0, help="report every so many simulated minutes")
    p.add_argument("--json", type=Path)
    p.add_argument(
        "--global-init", type=str, metavar="SEEDS", help="global initialisation over seeds: 1000,1001"
    )
    p.add_argument("--poses", type=int, default=10, help="random true poses per seed (--global-init)")
    p.add_argument("--turn", action="store_true", help="turn in place, 6 scans (--global-init)")
    p.add_argument("--clearance-m", type=float, default=1.0, help="true poses this far from anything")
    p.add_argument("--diagnose", action="store_true", help="per window: range-bias variable, measurements")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="an [estimator] setting (repeatable)"
    )
    args = p.parse_args()
    if args.global_init:
        seeds = [int(v) for v in args.global_init.split(",")]
        out = global_init(seeds, args.poses, args.turn, args.clearance_m)
        print(
            f"{out['poses']} poses: truth among hypotheses {out['truth_among_hypotheses']}, chosen "
            f"{out['chosen']} (right {out['chosen_right']}, wrong {out['chosen_wrong']}), not chosen "
            f"{out['not_chosen']}, budget hit {out['budget_hit']};"
            f" CPU p50 {out['cpu_s']['p50']:.2f} s max {out['cpu_s']['max']:.2f} s; "
            f"fields {out['field_build_cpu_s']['mean']:.2f} s; load {out['load_average_1min']:.1f}"
        )
        if args.json:
            args.json.write_text(json.dumps(out, indent=2))
        return
    if args.scan_rate_hz <= 0 or args.window_min < 0 or (args.hours is not None and args.hours <= 0):
        p.error("--scan-rate-hz and --hours must be positive, --window-min not negative")
    scans = round(args.hours * 3600 * args.scan_rate_hz) if args.hours else args.scans
    wall0 = time.monotonic()

    def on_window(windows: list[dict]) -> None:
        _print_window(windows[-1])
        if args.json:
            partial = {"partial": True, "scans_target": scans, "windows": windows}
            args.json.write_text(json.dumps(partial, indent=2))

    try:
        config = _config(args.set)
    except ValueError as e:
        p.error(f"--set: {e}")
    out = run(scans, args.seed, args.scan_rate_hz, args.window_min * 60, on_window, config, args.diagnose)
    out["estimator_settings"] = args.set
    out["wall_s"] = time.monotonic() - wall0
    lat = out["latency_ms"]
    mem = out["rss_mb"]
    cpu = out["cpu_ms"]
    print(
        f"{'scans':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'scans/s':>9} {'RSS MB':>8} {'MB/kscan':>9}"
        f" {'cpu p50':>8} {'cpu p99':>8} {'scans/cpu-s':>11} {'load':>6}"
    )
    row = f"{out['scans']:>8} {lat['p50']:>8.2f} {lat['p99']:>8.2f} {lat['max']:>8.2f}"
    row += f" {out['scans_per_s']:>9.0f}"
    row += f" {mem['end']:>8.1f} {mem['slope_mb_per_1000_scans']:>9.3f}"
    row += f" {cpu['p50']:>8.2f} {cpu['p99']:>8.2f} {out['scans_per_cpu_s']:>11.0f}"
    row += f" {out['load_average_1min']:>6.1f}"
    print(row)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
