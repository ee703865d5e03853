"""A simulated in-car gateway: drives of simulated vehicles uploaded exactly as the contract says.

Used by ``ridewatch demo``, ``ridewatch simulate drive`` and ``ridewatch bench scenarios``.

* **Drive** (:class:`DriveSpec` -> :func:`simulate`): a speed profile (knots, km/h), ISO 8608
  road segments, payload changes and faults at chosen drive times, the nonlinear options of
  :mod:`model.simulate` (one-sided tyres, an asymmetric damper, bump stops, tyre damping),
  through :func:`model.sensors.simulate_drive` (front-left accelerometer and DTPS, CAN speed).
* **Batches** (:func:`stream_batches`): ``batch_s`` of every channel per batch, all starting
  together at ``started_at``; ``sequence`` +1 per batch of the gateway; ``batch_id`` a UUID
  derived from (vehicle, gateway, sequence), so a retry reuses it.
* **Upload** (:func:`upload`): gzip body, device token; a 2xx answer ends it (the gateway
  deletes its copy); ``429``, ``503``, any other ``5xx`` and network errors are retried with
  the same body after ``Retry-After`` when the service sends one, else after an exponential
  backoff ``backoff_s * 2^attempt`` (capped at ``max_backoff_s``, with +-25 % jitter); any
  other ``4xx`` is final and raises at once (retrying cannot fix it).
"""

from __future__ import annotations

import datetime as dt
import gzip
import json
import random
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import httpx
import numpy as np

from detectors.vocabulary import DAMPER, SHORT_NAMES, SPRING, TYRE
from model.sensors import SensorStream
from model.simulate import LINEAR, Nonlinear, TyreContact, with_tyre_damping

DEFAULT_NODES = (
    {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
     "sensitivity": 3.770},
    {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
     "sensitivity": 11.43},
    {"node_id": "can", "sensor": "speed"},
)
#: The faults a drive can carry, by the vocabulary's short names.
FAULT_KINDS = SHORT_NAMES
_BATCH_NAMESPACE = uuid.UUID("0b8f6f3e-5d1c-4f7e-9a55-2d2f4a1c9e10")


class GatewayError(Exception):
    """A batch the service refused for good (a 4xx other than 429), or retries exhausted."""

    def __init__(self, message: str, status_code: int | None = None, body: str = ""):
        super().__init__(message)
        self.status_code = status_code
        self.body = body


# --- drives ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class FaultEvent:
    """From drive minute ``at_min`` on: ``kind`` (tyre / damper / spring) of ``size_pct`` at
    ``position`` (tyre: pressure drop in % of nominal gauge; damper / spring: loss of c / k, %)."""

    kind: str
    size_pct: float
    at_min: float
    position: str = "front_left"

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind {self.kind!r}: known {', '.join(FAULT_KINDS)}")
        if not 0.0 < self.size_pct < 100.0:
            raise ValueError(f"fault size {self.size_pct!r} %: must lie in (0, 100)")

    @classmethod
    def parse(cls, text: str) -> FaultEvent:
        """``KIND:SIZE@MINUTE`` (e.g. ``tyre:35@11``), optionally ``KIND:SIZE@MINUTE:POSITION``."""
        try:
            kind, rest = text.split(":", 1)
            size, rest = rest.split("@", 1)
            minute, _, position = rest.partition(":")
            return cls(kind, float(size), float(minute), position or "front_left")
        except ValueError as exc:
            raise ValueError(f"--fault {text!r}: expected KIND:SIZE@MINUTE ({exc})") from None


@dataclass(frozen=True)
class DriveSpec:
    """One simulated drive. Times in drive minutes from 0.

    ``speed_knots``: (minute, km/h) interpolated linearly (0 km/h: stopped); ``roads``:
    (minute, ISO 8608 class, waviness) from then on; ``payloads``: (minute, kg) carried from
    then on (at ``payload_x_m`` forward of the CG); ``faults``: :class:`FaultEvent` (each lasts
    to the end of the drive). ``rate_hz``: accelerometer and DTPS node rate. ``tyre_contact``,
    ``nonlinear`` and ``tyre_damping_ns_per_m`` (None: the profile's): the car's nonlinear
    options, all off by default.
    """

    minutes: float
    speed_knots: tuple[tuple[float, float], ...] = ((0.0, 60.0),)
    roads: tuple[tuple[float, str, float], ...] = ((0.0, "C", 2.0),)
    payloads: tuple[tuple[float, float], ...] = ()
    faults: tuple[FaultEvent, ...] = ()
    rate_hz: float = 1000.0
    seed: int = 0
    payload_x_m: float = 0.0
    noise_scale: float = 1.0
    tyre_contact: TyreContact = "linear"
    nonlinear: Nonlinear = LINEAR
    tyre_damping_ns_per_m: float | None = None

    def vehicle(self, params=None):
        """The car driven: ``params`` (default: the default profile) with the drive's tyre
        damping."""
        from model.parameters import load_profile
        return with_tyre_damping(params or load_profile(), self.tyre_damping_ns_per_m)

    def phases(self):
        """model.sensors.Phase list: at each payload or fault time, everything active so far."""
        from model.parameters import Faults
        from model.sensors import Phase

        times = sorted({0.0} | {m for m, _ in self.payloads} | {f.at_min for f in self.faults})
        phases = []
        for t in times:
            payload = max(((m, kg) for m, kg in self.payloads if m <= t), default=(0.0, 0.0))[1]
            active = [f for f in self.faults if f.at_min <= t]
            size_pct = {kind: {f.position: f.size_pct for f in active if f.kind == kind}
                        for kind in SHORT_NAMES}
            phases.append(Phase(60.0 * t, Faults(
                tyre_pressure_drop_pct=size_pct[TYRE.short],
                damper_scale={p: 1 - s / 100 for p, s in size_pct[DAMPER.short].items()},
                spring_scale={p: 1 - s / 100 for p, s in size_pct[SPRING.short].items()},
                payload_kg=payload, payload_x_m=self.payload_x_m)))
        return phases


def simulate(spec: DriveSpec, params=None) -> SensorStream:
    """The drive's sensor stream (front-left nodes, data time from 0) of ``spec.vehicle(params)``.
    """
    from model.sensors import RoadSegment, SensorNoise, simulate_drive

    knots = np.array(spec.speed_knots, float)
    if knots[-1, 0] < spec.minutes:  # hold the last speed to the end
        knots = np.vstack([knots, [spec.minutes, knots[-1, 1]]])
    roads = [RoadSegment(60.0 * m, c, w, spec.seed + 1 + k)
             for k, (m, c, w) in enumerate(spec.roads)]
    base = SensorNoise()
    noise = SensorNoise(accelerometer_ms2_rthz=base.accelerometer_ms2_rthz * spec.noise_scale,
                        dtps_kpa_rthz=base.dtps_kpa_rthz * spec.noise_scale)
    return simulate_drive(spec.vehicle(params), 60.0 * spec.minutes,
                          (60.0 * knots[:, 0], knots[:, 1]), roads=roads, phases=spec.phases(),
                          rate_hz=spec.rate_hz, noise=noise, seed=spec.seed,
                          tyre_contact=spec.tyre_contact, nonlinear=spec.nonlinear)


# --- batches and upload ----------------------------------------------------------------------

def rfc3339(t: dt.datetime) -> str:
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def stream_batches(stream: SensorStream, vehicle_id: str, started_at: dt.datetime,
                   nodes: Sequence[dict] = DEFAULT_NODES, gateway_id: str = "gw-sim",
                   batch_s: float = 10.0, first_sequence: int = 1) -> Iterator[dict]:
    """The stream as contract batches of ``batch_s`` (data time ``started_at`` = stream start).

    ``batch_id`` is a UUID derived from vehicle, gateway and sequence (a retry reuses it).
    """
    node_of = {(n["sensor"], n.get("position")): n["node_id"] for n in nodes}
    n_batches = int(np.ceil(max(c.duration_s for c in stream.channels) / batch_s - 1e-9))
    for b in range(n_batches):
        sequence = first_sequence + b
        channels = []
        for c in stream.channels:
            lo, hi = (int(round(k * batch_s * c.sample_rate_hz)) for k in (b, b + 1))
            channel = {"node_id": node_of[c.sensor, c.position], "sensor": c.sensor,
                       "sample_rate_hz": c.sample_rate_hz, "unit": c.unit,
                       "samples": np.asarray(c.samples[lo:hi], np.float32).tolist()}
            if c.position is not None:
                channel["position"] = c.position
            channels.append(channel)
        batch_id = uuid.uuid5(_BATCH_NAMESPACE, f"{vehicle_id}/{gateway_id}/{sequence}")
        yield {"batch_id": str(batch_id),
               "vehicle_id": vehicle_id, "gateway_id": gateway_id, "sequence": sequence,
               "started_at": rfc3339(started_at + dt.timedelta(seconds=b * batch_s)),
               "channels": channels}


def retryable(status_code: int) -> bool:
    """The contract: retry on 429 and on 5xx; never on any other 4xx."""
    return status_code == 429 or status_code >= 500


@dataclass
class UploadStats:
    """What uploads cost: batches stored, duplicates, retries and their causes."""

    stored: int = 0
    duplicate: int = 0
    retries: int = 0
    retry_causes: dict[str, int] = field(default_factory=dict)


def upload(client: httpx.Client, device_token: str, batch: dict, *, max_attempts: int = 8,
           backoff_s: float = 0.5, max_backoff_s: float = 30.0,
           sleep: Callable[[float], None] = time.sleep, stats: UploadStats | None = None,
           rng: random.Random | None = None) -> dict:
    """POST one batch (gzip) until a 2xx; retry rules in the module docstring. Returns the body."""
    body = gzip.compress(json.dumps(batch).encode(), compresslevel=1)
    headers = {"Authorization": f"Bearer {device_token}", "Content-Type": "application/json",
               "Content-Encoding": "gzip"}
    rng = rng or random.Random()
    for attempt in range(max_attempts):
        wait = min(max_backoff_s, backoff_s * 2**attempt) * rng.uniform(0.75, 1.25)
        try:
            response = client.post("/api/v1/ingest/batches", content=body, headers=headers)
        except httpx.TransportError as exc:
            cause = type(exc).__name__
        else:
            if response.is_success:
                out = response.json()
                if stats is not None:
                    setattr(stats, out["status"], getattr(stats, out["status"]) + 1)
                return out
            if not retryable(response.status_code):
                raise GatewayError(f"batch {batch['batch_id']} refused: {response.status_code} "
                                   f"{response.text[:300]}", response.status_code, response.text)
            cause = str(response.status_code)
            if "Retry-After" in response.headers:
                wait = min(max_backoff_s, float(response.headers["Retry-After"]))
        if stats is not None:
            stats.retries += 1
            stats.retry_causes[cause] = stats.retry_causes.get(cause, 0) + 1
        if attempt < max_attempts - 1:
            sleep(wait)
    raise GatewayError(f"batch {batch['batch_id']}: no 2xx after {max_attempts} attempts "
                       f"(last: {cause})")


def register_vehicle(client: httpx.Client, admin_token: str, vehicle_id: str,
                     nodes: Sequence[dict] = DEFAULT_NODES,
                     profile: str = "vauxhall-zafira-2001") -> str:
    """Register a vehicle (admin key); returns its device token."""
    response = client.post("/api/v1/vehicles",
                           headers={"Authorization": f"Bearer {admin_token}"},
                           json={"vehicle_id": vehicle_id, "profile": profile,
                                 "nodes": list(nodes)})
    if response.status_code != 201:
        raise GatewayError(f"registering {vehicle_id}: {response.status_code} "
                           f"{response.text[:300]}", response.status_code, response.text)
    return response.json()["device_token"]


def upload_stream(client: httpx.Client, device_token: str, stream: SensorStream, vehicle_id: str,
                  started_at: dt.datetime, *, nodes: Sequence[dict] = DEFAULT_NODES,
                  gateway_id: str = "gw-sim", batch_s: float = 10.0, first_sequence: int = 1,
                  stats: UploadStats | None = None,
                  every: Callable[[int, dict], None] | None = None, **retry) -> UploadStats:
    """Upload the whole stream batch by batch, in order; ``every(k, batch)`` after each one."""
    stats = stats if stats is not None else UploadStats()
    for k, batch in enumerate(stream_batches(stream, vehicle_id, started_at, nodes, gateway_id,
                                             batch_s, first_sequence), start=1):
        upload(client, device_token, batch, stats=stats, **retry)
        if every is not None:
            every(k, batch)
    return stats
