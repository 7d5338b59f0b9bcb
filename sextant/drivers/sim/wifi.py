"""Simulated Wi-Fi scanner: the RSSI of phones and access points as the robot's card reports it.

The model follows the RF-search seed (`002_…` §4.2.1, Table 4, §6.3.2):

* log-distance path loss ``rssi = a - 10 n log10(d)`` with ``a`` the RSSI at 1 m and ``n`` the exponent;
* a loss per wall crossed by the straight line on the floor plan (by ``SegmentKind``), and per floor
  slab the straight 3D path passes through (a slab is where a storey's floor is: a mezzanine deck is a
  slab only over the deck, so a link beside it or above it pays nothing; without slabs given, the
  loss is charged per floor index between the two ends);
* log-normal shadowing that is a smooth random field of the receiver position, so that the same place
  gives a similar value on every pass (a sum of random cosines, no grid to store);
* first-order reflections off nearby walls (image sources) added in power, so that a reflected path can
  make the signal stronger somewhere that is farther from the phone than a blocked nearer place;
* Rician fading per scan (Rayleigh when the direct path is blocked), receiver noise that grows as the
  signal weakens, integer dBm, a sensitivity floor, random misses and one scan per second.

Phones carry SSIDs ``PhoneArtifactXX`` (the seed calls this network name "BSSID"; here ``bssid`` is the
MAC address, as ``iw`` reports it) among ordinary access points.

Everything is pure: no I/O, no clock reads; randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
import string
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from sextant.schemas import Header, WifiObservation, WifiScan
from sextant.world.geometry import SegmentKind, Segments

NS_PER_S = 1_000_000_000

DEFAULT_WALL_LOSS_DB: Mapping[SegmentKind, float] = {
    SegmentKind.WALL: 8.0,  # interior brick or block wall at 2.4 GHz
    SegmentKind.PILLAR: 10.0,  # reinforced concrete
    SegmentKind.GLASS: 2.0,
    SegmentKind.DOOR: 3.0,
    SegmentKind.OBSTACLE: 1.5,
    SegmentKind.STICK: 0.0,
    SegmentKind.SLIDING_WALL: 4.0,
    SegmentKind.BUILDING: 15.0,  # outer concrete walls
}
"""Loss per wall crossed, by kind. Two faces of one wall (same ``owner``) closer than
``WifiConfig.same_wall_merge_m`` count once, so a thick wall drawn with two lines costs twice."""

REFLECTING_KINDS = frozenset(
    {SegmentKind.WALL, SegmentKind.PILLAR, SegmentKind.GLASS, SegmentKind.SLIDING_WALL, SegmentKind.BUILDING}
)

SAME_PLACE_M = 1e-3  # crossings this close along a path are one wall
_SHADOWING_TERMS = 48  # random cosines per field: enough for a near-Gaussian marginal
_EPS_T = 1e-9


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


@dataclass(frozen=True)
class Transmitter:
    """One radio: a phone or an access point, fixed in the world."""

    bssid: str  # MAC address, "aa:bb:cc:dd:ee:ff"
    ssid: str  # network name; phones are "PhoneArtifactXX"
    x_m: float
    y_m: float
    z_m: float
    floor: int
    rssi_at_1m_dbm: float = -30.0  # the seed's constant a (eq. 7), line of sight at 1 m
    channel: int = 6
    frequency_mhz: int = 2437

    def __post_init__(self) -> None:
        _require(len(self.bssid.split(":")) == 6, f"transmitter bssid {self.bssid!r} is not a MAC address")
        _require(-80.0 < self.rssi_at_1m_dbm < 10.0, f"{self.bssid}: rssi_at_1m_dbm out of range")
        _require(self.frequency_mhz > 0, f"{self.bssid}: frequency_mhz must be positive")

    @property
    def is_5ghz(self) -> bool:
        return self.frequency_mhz >= 4900


@dataclass(frozen=True)
class FloorSlab:
    """The slab a storey stands on: its elevation and where it is (polygons; ``None``: everywhere)."""

    elevation_m: float
    footprint_m: tuple[tuple[tuple[float, float], ...], ...] | None = None

    def covers(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point (N, 2) is over the slab (even-odd rule per polygon)."""
        if self.footprint_m is None:
            return np.ones(len(xy), bool)
        inside = np.zeros(len(xy), bool)
        for polygon in self.footprint_m:
            ring = np.asarray(polygon, float)
            odd = np.zeros(len(xy), bool)
            for (x0, y0), (x1, y1) in zip(ring, np.roll(ring, -1, axis=0), strict=True):
                spans = (y0 > xy[:, 1]) != (y1 > xy[:, 1])
                with np.errstate(divide="ignore", invalid="ignore"):
                    x_at = x0 + (xy[:, 1] - y0) * (x1 - x0) / (y1 - y0)
                odd ^= spans & (xy[:, 0] < x_at)
            inside |= odd
        return inside


@dataclass(frozen=True)
class WifiConfig:
    """Propagation and receiver parameters; defaults are an indoor 2.4 GHz building."""

    path_loss_exponent: float = 2.0  # walls and floors are explicit, so n is the line-of-sight exponent
    min_distance_m: float = 0.3  # the far-field model is meaningless closer than this
    wall_loss_db: Mapping[SegmentKind, float] = field(default_factory=lambda: dict(DEFAULT_WALL_LOSS_DB))
    same_wall_merge_m: float = 0.5
    floor_loss_db: float = 15.0  # per concrete slab crossed (per floor index without slabs given)
    shadowing_sigma_db: float = 4.0
    shadowing_correlation_m: float = 2.5
    reflections: bool = True
    reflection_loss_db: float = 6.0
    max_reflectors: int = 8  # nearest walls of each transmitter used as mirrors
    reflection_radius_m: float = 20.0
    rician_k_los_db: float = 6.0
    rician_k_nlos_db: float = -30.0  # effectively Rayleigh
    receiver_noise_strong_db: float = 1.0
    receiver_noise_weak_db: float = 3.0
    strong_rssi_dbm: float = -50.0  # receiver noise grows linearly from here ...
    weak_rssi_dbm: float = -90.0  # ... to here
    sensitivity_dbm: float = -95.0  # nothing weaker is reported
    dropout_probability: float = 0.05  # a transmitter missed in a scan (channel hop, beacon lost)
    scan_interval_s: float = 1.0
    scan_jitter_s: float = 0.05
    quantise_dbm: bool = True  # cards report integer dBm
    receive_5ghz: bool = True
    sentinel_rssi_dbm: float | None = None  # e.g. -100: report transmitters seen before but missed now
    interface: str = "wlan0"
    frame_id: str = "wifi"

    def __post_init__(self) -> None:
        _require(0.5 <= self.path_loss_exponent <= 8.0, "path_loss_exponent must be in [0.5, 8]")
        _require(self.min_distance_m > 0.0, "min_distance_m must be positive")
        _require(all(v >= 0.0 for v in self.wall_loss_db.values()), "wall_loss_db values must be >= 0")
        _require(self.same_wall_merge_m >= 0.0, "same_wall_merge_m must be >= 0")
        _require(self.floor_loss_db >= 0.0, "floor_loss_db must be >= 0")
        _require(self.shadowing_sigma_db >= 0.0, "shadowing_sigma_db must be >= 0")
        _require(self.shadowing_correlation_m > 0.0, "shadowing_correlation_m must be positive")
        _require(self.reflection_loss_db >= 0.0, "reflection_loss_db must be >= 0")
        _require(self.max_reflectors >= 0, "max_reflectors must be >= 0")
        _require(self.receiver_noise_strong_db >= 0.0, "receiver noise must be >= 0")
        _require(self.receiver_noise_weak_db >= 0.0, "receiver noise must be >= 0")
        _require(self.strong_rssi_dbm > self.weak_rssi_dbm, "strong_rssi_dbm must exceed weak_rssi_dbm")
        _require(0.0 <= self.dropout_probability < 1.0, "dropout_probability must be in [0, 1)")
        _require(self.scan_interval_s > 0.0, "scan_interval_s must be positive")
        _require(0.0 <= self.scan_jitter_s < self.scan_interval_s, "scan_jitter_s must be in [0, interval)")


def random_mac(rng: np.random.Generator) -> str:
    """A locally administered unicast MAC address."""
    octets = rng.integers(0, 256, size=6)
    octets[0] = (octets[0] & 0xFC) | 0x02
    return ":".join(f"{int(o):02x}" for o in octets)


def phone_ssid(rng: np.random.Generator) -> str:
    """``PhoneArtifactXX`` with two random letters or digits, as the SubT rules name phones."""
    alphabet = string.ascii_uppercase + string.digits
    return "PhoneArtifact" + "".join(alphabet[int(i)] for i in rng.integers(0, len(alphabet), size=2))


def make_phone(
    x_m: float, y_m: float, z_m: float, floor: int, rng: np.random.Generator, rssi_at_1m_dbm: float = -32.0
) -> Transmitter:
    """A phone hotspot on 2.4 GHz (the SubT phones had no 5 GHz)."""
    channel = int(rng.choice([1, 6, 11]))
    return Transmitter(
        random_mac(rng), phone_ssid(rng), x_m, y_m, z_m, floor, rssi_at_1m_dbm, channel, 2407 + 5 * channel
    )


_AP_NAMES = ("eduroam", "Guest", "FACILITY-IOT", "DIRECT-7F-Printer", "SCADA-01", "camnet", "")


def make_access_points(
    count: int,
    bounds_m: tuple[float, float, float, float],
    floors: Sequence[int],
    rng: np.random.Generator,
    floor_height_m: float = 4.0,
) -> list[Transmitter]:
    """Ordinary access points spread over ``bounds_m`` (x_min, y_min, x_max, y_max) on ``floors``."""
    _require(count >= 0, "count must be >= 0")
    _require(bounds_m[2] > bounds_m[0] and bounds_m[3] > bounds_m[1], f"empty bounds {bounds_m}")
    aps = []
    for _ in range(count):
        floor = int(rng.choice(list(floors)))
        five = bool(rng.random() < 0.4)
        channel = int(rng.choice([36, 40, 44, 48, 149])) if five else int(rng.choice([1, 6, 11]))
        freq = 5000 + 5 * channel if five else 2407 + 5 * channel
        aps.append(
            Transmitter(
                bssid=random_mac(rng),
                ssid=str(rng.choice(_AP_NAMES)),
                x_m=float(rng.uniform(bounds_m[0], bounds_m[2])),
                y_m=float(rng.uniform(bounds_m[1], bounds_m[3])),
                z_m=floor * floor_height_m + 2.5,  # ceiling mounted
                floor=floor,
                rssi_at_1m_dbm=float(rng.uniform(-28.0, -20.0)),
                channel=channel,
                frequency_mhz=freq,
            )
        )
    return aps


@dataclass(frozen=True)
class _FloorWalls:
    """The walls of one floor as arrays, with each segment's loss and whether it mirrors."""

    p1: np.ndarray
    p2: np.ndarray
    loss_db: np.ndarray
    owner: np.ndarray
    reflects: np.ndarray
    lo: np.ndarray  # per-segment bounding boxes, for culling
    hi: np.ndarray

    @staticmethod
    def build(segments: Segments, config: WifiConfig) -> _FloorWalls:
        kinds = [SegmentKind(int(k)) for k in segments.kind]
        loss = np.array([config.wall_loss_db.get(k, 0.0) for k in kinds], dtype=float)
        reflects = np.array([k in REFLECTING_KINDS for k in kinds], dtype=bool)
        p1, p2 = np.asarray(segments.p1, float), np.asarray(segments.p2, float)
        owner = np.asarray(segments.owner, int)
        return _FloorWalls(p1, p2, loss, owner, reflects, np.minimum(p1, p2), np.maximum(p1, p2))

    def __len__(self) -> int:
        return int(self.p1.shape[0])


@dataclass(frozen=True)
class _Mirror:
    """A first-order image source: transmitter ``tx`` mirrored in wall ``wall`` of its floor."""

    tx: int
    wall: int
    image_xy: np.ndarray


def _crossings(a: np.ndarray, b: np.ndarray, walls: _FloorWalls) -> tuple[np.ndarray, np.ndarray]:
    """For P paths a→b (P, 2): a (P, S) mask of walls crossed strictly inside each path, and where (0..1)."""
    n_paths, n_walls = a.shape[0], len(walls)
    hit = np.zeros((n_paths, n_walls), bool)
    t = np.zeros((n_paths, n_walls))
    # Bounding boxes first: most walls of a large building are nowhere near a given path.
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    near = (
        (walls.lo[None, :, 0] <= hi[:, None, 0])
        & (walls.hi[None, :, 0] >= lo[:, None, 0])
        & (walls.lo[None, :, 1] <= hi[:, None, 1])
        & (walls.hi[None, :, 1] >= lo[:, None, 1])
    )
    pi, si = np.nonzero(near)
    if pi.size == 0:
        return hit, t
    r = b[pi] - a[pi]
    s = walls.p2[si] - walls.p1[si]
    q = walls.p1[si] - a[pi]
    denom = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = (q[:, 0] * s[:, 1] - q[:, 1] * s[:, 0]) / denom
        uu = (q[:, 0] * r[:, 1] - q[:, 1] * r[:, 0]) / denom
    ok = (denom != 0.0) & (tt > _EPS_T) & (tt < 1.0 - _EPS_T) & (uu >= 0.0) & (uu <= 1.0)
    hit[pi[ok], si[ok]] = True
    t[pi[ok], si[ok]] = tt[ok]
    return hit, t


def _path_wall_loss_db(
    a: np.ndarray, b: np.ndarray, walls: _FloorWalls, merge_m: float, exclude: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Total wall loss (dB) and number of walls crossed for each path a→b.

    ``exclude``: per path, a wall index that does not count (the mirror a reflected path bounces off).
    """
    n_paths = a.shape[0]
    if len(walls) == 0 or n_paths == 0:
        return np.zeros(n_paths), np.zeros(n_paths, int)
    hit, t = _crossings(a, b, walls)
    if exclude is not None:
        hit[np.arange(n_paths), exclude] = False
    loss = np.zeros(n_paths)
    count = np.zeros(n_paths, int)
    lengths = np.linalg.norm(b - a, axis=1)
    for p in np.flatnonzero(hit.any(axis=1)):
        idx = np.flatnonzero(hit[p])
        idx = idx[np.argsort(t[p, idx])]
        last_owner, last_t, last_any_t = -2, -np.inf, -np.inf
        for i in idx:
            owner = int(walls.owner[i])
            gap_m = (t[p, i] - last_t) * lengths[p]
            # Two faces of one wall drawn as two lines are one obstacle for the radio; so is one wall
            # drawn twice (on two floor plans) or two segments meeting where the path passes.
            same_place = (t[p, i] - last_any_t) * lengths[p] <= SAME_PLACE_M
            last_any_t = t[p, i]
            if same_place or (owner >= 0 and owner == last_owner and gap_m <= merge_m):
                continue
            loss[p] += walls.loss_db[i]
            count[p] += 1
            last_owner, last_t = owner, t[p, i]
    return loss, count


def _mirror_point(point: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    d = p2 - p1
    t = float(np.dot(point - p1, d) / np.dot(d, d))
    foot = p1 + t * d
    return 2.0 * foot - point


def _point_segment_distance_m(point: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    d = p2 - p1
    len2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", point[None, :] - p1, d) / len2, 0.0, 1.0)
    return np.linalg.norm(p1 + t[:, None] * d - point[None, :], axis=1)


class ShadowingField:
    """A smooth, stationary Gaussian random field in dB over the plane (squared-exponential covariance).

    Built from random cosines (random Fourier features): cheap to evaluate anywhere, nothing to store
    but the frequencies, and identical for identical seeds.
    """

    def __init__(self, sigma_db: float, correlation_m: float, seed: Sequence[int]) -> None:
        rng = np.random.default_rng(list(seed))
        self._scale = sigma_db * math.sqrt(2.0 / _SHADOWING_TERMS)
        self._omega = rng.normal(0.0, 1.0 / correlation_m, size=(_SHADOWING_TERMS, 2))
        self._phase = rng.uniform(0.0, 2.0 * math.pi, size=_SHADOWING_TERMS)

    def value_db(self, x_m: float | np.ndarray, y_m: float | np.ndarray) -> np.ndarray:
        xy = np.stack(np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float)), axis=-1)
        return self._scale * np.cos(xy @ self._omega.T + self._phase).sum(axis=-1)


class WifiScanner:
    """The robot's Wi-Fi card scanning the given transmitters in a world of walls.

    ``walls_by_floor`` maps a floor index to the walls of that floor (world coordinates, metres).
    ``measure`` makes one scan now; ``poll`` makes one when the 1 Hz schedule says it is due.
    """

    def __init__(
        self,
        transmitters: Sequence[Transmitter],
        walls_by_floor: Mapping[int, Segments],
        config: WifiConfig,
        rng: np.random.Generator,
        slabs: Mapping[int, FloorSlab] | None = None,
    ) -> None:
        """``slabs``: per floor index the slab it stands on; links pay ``floor_loss_db`` per slab
        their straight path passes through. ``None``: per floor index between the ends."""
        bssids = [t.bssid for t in transmitters]
        _require(len(set(bssids)) == len(bssids), "transmitter BSSIDs must be unique")
        self.config = config
        self.transmitters = tuple(transmitters)
        self._rng = rng
        self._walls = {int(f): _FloorWalls.build(s, config) for f, s in walls_by_floor.items()}
        self._slabs = None if slabs is None else dict(slabs)
        self._plan_pairs: dict[tuple[int, int], _FloorWalls] = {}
        self._empty = _FloorWalls.build(Segments.empty(), config)
        self._tx_xy = np.array([[t.x_m, t.y_m] for t in transmitters], float).reshape(-1, 2)
        self._tx_z = np.array([t.z_m for t in transmitters], float)
        self._tx_floor = np.array([t.floor for t in transmitters], int)
        self._tx_a = np.array([t.rssi_at_1m_dbm for t in transmitters], float)
        self._mirrors = self._find_mirrors() if config.reflections else []
        self._field_seed = int(rng.integers(0, 2**62))
        self._fields: dict[tuple[int, int], ShadowingField] = {}
        self._seen: set[int] = set()
        self._next_scan_ns: int | None = None

    # -- public ---------------------------------------------------------------------------------------

    def poll(self, stamp_ns: int, position_m: Sequence[float], floor: int) -> WifiScan | None:
        """A scan if one is due at ``stamp_ns`` (every ``scan_interval_s`` with jitter), else None."""
        if self._next_scan_ns is not None and stamp_ns < self._next_scan_ns:
            return None
        jitter_s = self._rng.uniform(-self.config.scan_jitter_s, self.config.scan_jitter_s)
        self._next_scan_ns = stamp_ns + int((self.config.scan_interval_s + jitter_s) * NS_PER_S)
        return self.measure(stamp_ns, position_m, floor)

    def measure(self, stamp_ns: int, position_m: Sequence[float], floor: int) -> WifiScan:
        """One scan from the receiver antenna at ``position_m`` (x, y, z in metres) on ``floor``."""
        mean_dbm, los = self._mean_dbm(position_m, floor)
        rssi = mean_dbm + self._fading_db(los) + self._receiver_noise_db(mean_dbm)
        if self.config.quantise_dbm:
            rssi = np.round(rssi)
        heard = (rssi >= self.config.sensitivity_dbm) & self._band_ok()
        heard &= self._rng.random(len(rssi)) >= self.config.dropout_probability
        return self._scan_message(stamp_ns, rssi, heard)

    def mean_rssi_dbm(self, position_m: Sequence[float], floor: int) -> np.ndarray:
        """Large-scale RSSI (path loss, walls, floors, reflections, shadowing; no fading or noise).

        Per transmitter, in the order given. For evaluation and tests; services never see it.
        """
        return self._mean_dbm(position_m, floor)[0]

    # -- propagation ----------------------------------------------------------------------------------

    def _mean_dbm(self, position_m: Sequence[float], floor: int) -> tuple[np.ndarray, np.ndarray]:
        """Mean received power per transmitter (dBm) and whether the direct path is clear."""
        _require(len(position_m) == 3, "position_m must be (x, y, z) in metres")
        rx = np.asarray(position_m[:2], float)
        rx_z = float(position_m[2])
        direct_dbm, los = self._direct_dbm(rx, rx_z, floor)
        power_mw = 10.0 ** (direct_dbm / 10.0)
        if self._mirrors:
            power_mw += self._reflected_mw(rx, rx_z, floor)
        with np.errstate(divide="ignore"):
            total_dbm = 10.0 * np.log10(power_mw)
        return total_dbm + self._shadowing_db(rx, floor), los

    def _free_space_dbm(self, a_dbm: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
        d = np.maximum(distance_m, self.config.min_distance_m)
        return a_dbm - 10.0 * self.config.path_loss_exponent * np.log10(d)

    def _direct_dbm(self, rx: np.ndarray, rx_z: float, floor: int) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.transmitters)
        d3 = np.sqrt(np.sum((self._tx_xy - rx) ** 2, axis=1) + (self._tx_z - rx_z) ** 2)
        rx_xy = np.broadcast_to(rx, (n, 2))
        wall_db, crossed = _path_wall_loss_db(
            self._tx_xy, rx_xy, self._walls.get(floor, self._empty), self.config.same_wall_merge_m
        )
        # A link between floors also has to leave the transmitter's own floor plan; a wall drawn on
        # both plans (one rising through both storeys) is one wall.
        for f in np.unique(self._tx_floor[self._tx_floor != floor]):
            sel = self._tx_floor == f
            wall_db[sel], crossed[sel] = _path_wall_loss_db(
                self._tx_xy[sel], rx_xy[sel], self._both_plans(floor, int(f)), self.config.same_wall_merge_m
            )
        slabs = self._slabs_crossed(rx, rx_z, floor)
        floors_db = self.config.floor_loss_db * slabs
        los = (crossed == 0) & ((self._tx_floor == floor) if self._slabs is None else (slabs == 0))
        return self._free_space_dbm(self._tx_a, d3) - wall_db - floors_db, los

    def _both_plans(self, floor_a: int, floor_b: int) -> _FloorWalls:
        key = (floor_a, floor_b)
        if key not in self._plan_pairs:
            a, b = self._walls.get(floor_a, self._empty), self._walls.get(floor_b, self._empty)
            shift = int(max(a.owner.max(initial=-1), 0)) + 1  # owners stay distinct across the plans
            owner_b = np.where(b.owner >= 0, b.owner + shift, b.owner)
            self._plan_pairs[key] = _FloorWalls(*(
                np.concatenate([getattr(a, n), v])
                for n, v in (("p1", b.p1), ("p2", b.p2), ("loss_db", b.loss_db), ("owner", owner_b),
                             ("reflects", b.reflects), ("lo", b.lo), ("hi", b.hi))
            ))  # fmt: skip
        return self._plan_pairs[key]

    def _slabs_crossed(self, rx: np.ndarray, rx_z: float, floor: int) -> np.ndarray:
        """Per transmitter, the slabs on the straight path from the receiver (strictly between the
        two heights, over the slab's footprint where the path passes its elevation)."""
        if self._slabs is None:
            return np.abs(self._tx_floor - floor).astype(float)
        out = np.zeros(len(self.transmitters))
        for slab in self._slabs.values():
            lo, hi = np.minimum(self._tx_z, rx_z), np.maximum(self._tx_z, rx_z)
            through = (lo < slab.elevation_m) & (slab.elevation_m < hi)
            if not through.any():
                continue
            t = (slab.elevation_m - rx_z) / np.where(through, self._tx_z - rx_z, 1.0)
            at = rx + t[:, None] * (self._tx_xy - rx)
            out += through & slab.covers(at)
        return out

    def _find_mirrors(self) -> list[_Mirror]:
        mirrors = []
        for i, tx in enumerate(self.transmitters):
            walls = self._walls.get(tx.floor, self._empty)
            if len(walls) == 0 or self.config.max_reflectors == 0:
                continue
            dist = _point_segment_distance_m(self._tx_xy[i], walls.p1, walls.p2)
            candidates = np.flatnonzero(walls.reflects & (dist <= self.config.reflection_radius_m))
            for w in candidates[np.argsort(dist[candidates])][: self.config.max_reflectors]:
                image = _mirror_point(self._tx_xy[i], walls.p1[w], walls.p2[w])
                mirrors.append(_Mirror(i, int(w), image))
        return mirrors

    def _reflected_mw(self, rx: np.ndarray, rx_z: float, floor: int) -> np.ndarray:
        """Power (mW) per transmitter summed over its valid first-order reflections."""
        out = np.zeros(len(self.transmitters))
        mirrors = [m for m in self._mirrors if self.transmitters[m.tx].floor == floor]
        walls = self._walls.get(floor, self._empty)
        if not mirrors:
            return out
        tx_idx = np.array([m.tx for m in mirrors])
        wall_idx = np.array([m.wall for m in mirrors])
        images = np.stack([m.image_xy for m in mirrors])
        bounce = _specular_points(images, rx, walls.p1[wall_idx], walls.p2[wall_idx])
        ok = ~np.isnan(bounce[:, 0])
        if not ok.any():
            return out
        tx_idx, wall_idx, images, bounce = tx_idx[ok], wall_idx[ok], images[ok], bounce[ok]
        merge = self.config.same_wall_merge_m
        leg1_db, _ = _path_wall_loss_db(self._tx_xy[tx_idx], bounce, walls, merge, exclude=wall_idx)
        rx_xy = np.broadcast_to(rx, bounce.shape)
        leg2_db, _ = _path_wall_loss_db(bounce, rx_xy, walls, merge, exclude=wall_idx)
        d3 = np.sqrt(np.sum((images - rx) ** 2, axis=1) + (self._tx_z[tx_idx] - rx_z) ** 2)
        dbm = (
            self._free_space_dbm(self._tx_a[tx_idx], d3) - self.config.reflection_loss_db - leg1_db - leg2_db
        )
        np.add.at(out, tx_idx, 10.0 ** (dbm / 10.0))
        return out

    def _shadowing_db(self, rx: np.ndarray, floor: int) -> np.ndarray:
        if self.config.shadowing_sigma_db == 0.0:
            return np.zeros(len(self.transmitters))
        return np.array([self._field(i, floor).value_db(rx[0], rx[1]) for i in range(len(self.transmitters))])

    def _field(self, tx_index: int, floor: int) -> ShadowingField:
        key = (tx_index, floor)
        if key not in self._fields:
            # Seeded by (scanner seed, transmitter, floor), so the field does not depend on call order.
            self._fields[key] = ShadowingField(
                self.config.shadowing_sigma_db,
                self.config.shadowing_correlation_m,
                (self._field_seed, tx_index, floor + 1_000),
            )
        return self._fields[key]

    # -- receiver -------------------------------------------------------------------------------------

    def _fading_db(self, los: np.ndarray) -> np.ndarray:
        """Rician power gain per transmitter (unit mean), in dB; Rayleigh-like when the path is blocked."""
        k = 10.0 ** (np.where(los, self.config.rician_k_los_db, self.config.rician_k_nlos_db) / 10.0)
        n = len(los)
        scatter = (self._rng.normal(size=n) + 1j * self._rng.normal(size=n)) / math.sqrt(2.0)
        phase = self._rng.uniform(0.0, 2.0 * math.pi, size=n)
        h = np.sqrt(k / (k + 1.0)) * np.exp(1j * phase) + np.sqrt(1.0 / (k + 1.0)) * scatter
        return 10.0 * np.log10(np.maximum(np.abs(h) ** 2, 1e-12))

    def _receiver_noise_db(self, mean_dbm: np.ndarray) -> np.ndarray:
        c = self.config
        weakness = np.clip((c.strong_rssi_dbm - mean_dbm) / (c.strong_rssi_dbm - c.weak_rssi_dbm), 0.0, 1.0)
        sigma = c.receiver_noise_strong_db + weakness * (
            c.receiver_noise_weak_db - c.receiver_noise_strong_db
        )
        return self._rng.normal(size=len(mean_dbm)) * sigma

    def _band_ok(self) -> np.ndarray:
        if self.config.receive_5ghz:
            return np.ones(len(self.transmitters), bool)
        return np.array([not t.is_5ghz for t in self.transmitters], bool)

    def _scan_message(self, stamp_ns: int, rssi: np.ndarray, heard: np.ndarray) -> WifiScan:
        scan = WifiScan(header=Header(stamp_ns=stamp_ns, frame_id=self.config.frame_id))
        scan.interface = self.config.interface
        sentinel = self.config.sentinel_rssi_dbm
        for i, tx in enumerate(self.transmitters):
            if heard[i]:
                self._seen.add(i)
                value = float(rssi[i])
            elif sentinel is not None and i in self._seen:
                value = float(sentinel)  # what the seed's logs hold for "nothing received"
            else:
                continue
            scan.observations.append(
                WifiObservation(
                    bssid=tx.bssid,
                    ssid=tx.ssid,
                    rssi_dbm=value,
                    channel=tx.channel,
                    frequency_mhz=tx.frequency_mhz,
                )
            )
        return scan


def _specular_points(images: np.ndarray, rx: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """Where the line image→rx meets its mirror segment p1→p2 (NaN where it misses the segment)."""
    r = rx[None, :] - images
    s = p2 - p1
    denom = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    q = p1 - images
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (q[:, 0] * s[:, 1] - q[:, 1] * s[:, 0]) / denom
        u = (q[:, 0] * r[:, 1] - q[:, 1] * r[:, 0]) / denom
        ok = (denom != 0.0) & (t > _EPS_T) & (t < 1.0 - _EPS_T) & (u >= 0.0) & (u <= 1.0)
        points = images + t[:, None] * r
    points[~ok] = np.nan
    return points
