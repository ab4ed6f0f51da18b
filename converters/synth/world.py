"""Deterministic seeded street world: road, sidewalks, buildings, static and moving objects, ego trajectory.

Local world frame: x east, y north, z up, ground at z = 0 (dataset writers add their own global offsets).
Moving things travel in *flows* (a lane or sidewalk band with a shared smooth speed profile); each member keeps
its own offset plus a small smooth wobble, so members of a flow never overlap and every velocity is the exact
derivative of a smooth trajectory.  The ego is the first member of the ego-lane flow.  The vehicle frame of the
ego is FLU (x forward, y left, z up) with its origin on the ground below the rear-axle reference point.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from converters.synth import road as rd
from converters.synth.catalogue import DENSITY_PER_100M, KINDS, Kind
from converters.synth.geometry import pose_from_xyz_yaw
from converters.synth.materials import PALETTES

EGO_SIZE = (4.77, 1.82, 1.47)      # VW Passat-like ego body (l, w, h)
EGO_REAR_OVERHANG = 1.6            # body starts this far behind the vehicle origin
MARGIN = 160.0                     # road beyond the ego path at both ends (covers LiDAR range)
SCENERY_RADIUS = 220.0             # static scenery further than this from the ego is not meshed


@dataclass(frozen=True)
class SpeedProfile:
    """v(t) = mean + sum_i a_i sin(w_i t + p_i); travelled distance in closed form."""

    mean: float
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    @staticmethod
    def sample(rng, mean, relative_variation, min_period=6.0, max_period=30.0, terms=2) -> "SpeedProfile":
        amplitude = rng.dirichlet(np.ones(terms)) * relative_variation * mean
        return SpeedProfile(mean, amplitude, 2 * np.pi / rng.uniform(min_period, max_period, terms),
                            rng.uniform(0, 2 * np.pi, terms))

    def speed(self, t):
        t = np.asarray(t, dtype=np.float64)[..., None]
        return self.mean + np.sum(self.amplitude * np.sin(self.omega * t + self.phase), -1)

    def distance(self, t):
        t = np.asarray(t, dtype=np.float64)[..., None]
        return self.mean * t[..., 0] + np.sum(
            self.amplitude / self.omega * (np.cos(self.phase) - np.cos(self.omega * t + self.phase)), -1)


@dataclass(frozen=True)
class Flow:
    """Movers along the road at a fixed lateral offset; direction +1 (increasing s) or -1."""

    lateral: float
    direction: int
    profile: SpeedProfile


@dataclass(frozen=True)
class Actor:
    """One object of the world.  ``flow`` is None for static objects."""

    index: int
    kind: Kind
    size: np.ndarray                 # (3,) l, w, h
    colour: tuple[float, float, float]
    s0: float
    lateral: float
    yaw_offset: float
    support: float                   # height of the surface it stands on
    flow: Flow | None = None
    wobble: tuple[float, float, float] = (0.0, 1.0, 0.0)   # amplitude (m), omega, phase

    @property
    def moving(self) -> bool:
        return self.flow is not None


@dataclass(frozen=True)
class Structure:
    """Building or wall: a z-up box on the ground."""

    template: str
    centre: np.ndarray               # (3,)
    yaw: float
    size: np.ndarray                 # (3,)
    colour: tuple[float, float, float]


@dataclass
class World:
    seed: int
    road: rd.Road
    times: np.ndarray                # (F,) seconds since the first frame
    ego_flow: Flow
    ego_s0: float
    actors: list[Actor]
    structures: list[Structure]
    sun_direction: np.ndarray        # (3,) unit vector towards the sun
    _cache: dict = field(default_factory=dict, repr=False)

    # --- ego ---------------------------------------------------------------------------------------------
    def ego_s(self, t):
        return self.ego_s0 + self.ego_flow.profile.distance(t)

    def ego_pose(self, t) -> np.ndarray:
        """T_world_vehicle ``(..., 4, 4)`` at times ``t (...)``."""
        xy, heading = self.road.place(self.ego_s(t), np.full(np.shape(t), self.ego_flow.lateral))
        xyz = np.concatenate([xy, np.zeros(np.shape(t) + (1,))], -1)
        return pose_from_xyz_yaw(xyz, heading)

    # --- objects -----------------------------------------------------------------------------------------
    def actor_states(self, t: float):
        """Box centres ``(A, 3)``, yaw ``(A,)`` and velocities ``(A, 3)`` (world frame) of all actors at time t."""
        centre, yaw = self._actor_poses(t)
        step = 1e-3
        ahead, _ = self._actor_poses(t + step)
        behind, _ = self._actor_poses(t - step)
        return centre, yaw, (ahead - behind) / (2 * step)

    def _actor_poses(self, t: float):
        s = np.empty(len(self.actors))
        lateral = np.empty(len(self.actors))
        yaw_offset = np.empty(len(self.actors))
        z = np.empty(len(self.actors))
        for i, actor in enumerate(self.actors):
            s[i] = actor.s0
            if actor.flow is not None:
                amplitude, omega, phase = actor.wobble
                s[i] += actor.flow.direction * actor.flow.profile.distance(t) + amplitude * np.sin(omega * t + phase)
            lateral[i] = actor.lateral
            yaw_offset[i] = actor.yaw_offset
            z[i] = actor.support + actor.kind.elevation + actor.size[2] / 2
        xy, heading = self.road.place(s, lateral)
        return np.concatenate([xy, z[:, None]], 1), heading + yaw_offset

    @property
    def sizes(self) -> np.ndarray:
        """Actor box sizes ``(A, 3)`` (l, w, h)."""
        return np.array([a.size for a in self.actors]).reshape(-1, 3)


def generate_world(seed: int, n_frames: int, frame_interval: float) -> World:
    """The world of ``seed`` for a recording of ``n_frames`` frames ``frame_interval`` seconds apart."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
    times = np.arange(n_frames) * frame_interval
    duration = float(times[-1]) if n_frames > 1 else 0.0

    ego_profile = SpeedProfile.sample(rng, rng.uniform(6.5, 10.0), rng.uniform(0.3, 0.55))
    oncoming = SpeedProfile.sample(rng, rng.uniform(8.0, 12.0), 0.25)
    bikes = SpeedProfile.sample(rng, rng.uniform(3.8, 5.5), 0.2)
    walk = SpeedProfile.sample(rng, rng.uniform(1.1, 1.5), 0.15, 4.0, 12.0)
    extent = max(ego_profile.distance(duration), 0.0)
    travel = 12.0 * 1.3 * duration + 20.0           # longest distance any flow member moves
    # Movers start in [travel, length - travel], so they stay on the road and still surround the ego at the end.
    length = 4 * travel + 2 * MARGIN + extent
    road = rd.generate_road(rng, length)
    ego_s0 = 2 * travel + MARGIN

    flows = {
        "ego_lane": Flow(-rd.LANE_CENTRE, +1, ego_profile),
        "oncoming": Flow(+rd.LANE_CENTRE, -1, oncoming),
        "bike_right": Flow(-rd.BIKE_LANE_CENTRE, +1, bikes),
        "bike_left": Flow(+rd.BIKE_LANE_CENTRE, -1, bikes),
    }
    walk_centre = rd.SIDEWALK_INNER + rd.SIDEWALK_WIDTH / 2
    for side in (-1, 1):
        flows[f"walk_{side}_+"] = Flow(side * (walk_centre - 0.45), +1, walk)
        flows[f"walk_{side}_-"] = Flow(side * (walk_centre + 0.45), -1, walk)

    builder = _ActorBuilder(rng)
    # Traffic in the ego lane keeps its gap to the ego (it shares the ego's speed profile).
    for kind_name in rng.choice(["car", "car", "moving_van", "motorcyclist", "bus", "truck"], rng.integers(1, 4)):
        builder.add_member(KINDS[kind_name], flows["ego_lane"], ego_s0, rng.choice([-1, 1]) * rng.uniform(12, 45))
    kinds_by_placement: dict[str, list[str]] = {}
    for kind in KINDS.values():
        kinds_by_placement.setdefault(kind.placement, []).append(kind.name)
    for kind_name in KINDS:
        kind = KINDS[kind_name]
        count = rng.poisson(DENSITY_PER_100M[kind_name] * length / 100.0)
        for _ in range(count):
            s = rng.uniform(travel, length - travel) if kind.moving else rng.uniform(0, length)
            side = rng.choice([-1, 1])
            if kind.placement == "lane" and kind.moving:
                if kind_name == "car" or rng.random() < 0.75:
                    builder.add_member(kind, flows["oncoming"], s, 0.0)
            elif kind.placement == "bike_lane":
                builder.add_member(kind, flows["bike_right" if side < 0 else "bike_left"], s, 0.0)
            elif kind.placement == "sidewalk" and kind.moving:
                builder.add_member(kind, flows[f"walk_{side}_{rng.choice(['+', '-'])}"], s, 0.0)
            else:
                builder.add_static(kind, s, side)
    # Keep moving objects clear of the ego at every frame.
    actors = [a for a in builder.actors if not (a.flow is flows["ego_lane"] and abs(a.s0 - ego_s0) < 8.0)]
    actors = [Actor(i, a.kind, a.size, a.colour, a.s0, a.lateral, a.yaw_offset, a.support, a.flow, a.wobble)
              for i, a in enumerate(actors)]

    elevation = np.radians(rng.uniform(25, 60))
    azimuth = rng.uniform(-np.pi, np.pi)
    sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return World(seed=seed, road=road, times=times, ego_flow=flows["ego_lane"], ego_s0=ego_s0, actors=actors,
                 structures=_structures(rng, road), sun_direction=sun)


class _ActorBuilder:
    """Samples actor sizes/colours and keeps members of a flow and static objects of a strip apart."""

    def __init__(self, rng):
        self.rng = rng
        self.actors: list[Actor] = []
        self._occupied: dict[object, list[tuple[float, float]]] = {}

    def _size(self, kind: Kind) -> np.ndarray:
        mean, std = np.array(kind.size_mean), np.array(kind.size_std)
        return mean + std * np.clip(self.rng.standard_normal(3), -2, 2)

    def _colour(self, kind: Kind):
        palette = PALETTES[kind.palette]
        return tuple(palette[self.rng.integers(len(palette))])

    def _reserve(self, key, s, half_length, gap) -> bool:
        spans = self._occupied.setdefault(key, [])
        if any(abs(s - c) < half_length + h + gap for c, h in spans):
            return False
        spans.append((s, half_length))
        return True

    def add_member(self, kind: Kind, flow: Flow, s_ref: float, offset: float):
        size = self._size(kind)
        s0 = s_ref + offset
        amplitude = min(1.0, 0.2 * size[0]) if flow.profile.mean > 2 else 0.3
        if not self._reserve(id(flow), s0, size[0] / 2, 2 * amplitude + 1.5):
            return
        wobble = (amplitude, 2 * np.pi / self.rng.uniform(8, 20), self.rng.uniform(0, 2 * np.pi))
        yaw_offset = 0.0 if flow.direction > 0 else np.pi
        support = rd.SIDEWALK_HEIGHT if abs(flow.lateral) > rd.ROAD_HALF_WIDTH else 0.0
        self.actors.append(Actor(len(self.actors), kind, size, self._colour(kind), s0, flow.lateral, yaw_offset,
                                 support, flow, wobble))

    def add_static(self, kind: Kind, s: float, side: int):
        rng = self.rng
        size = self._size(kind)
        if kind.placement == "parking":
            lateral, strip, gap = rd.PARKING_CENTRE, "parking", 0.8
            yaw_offset = (0.0 if side < 0 else np.pi) + rng.normal(0, 0.03)
            support = 0.0
        elif kind.placement == "kerbside":
            lateral, strip, gap = rd.SIDEWALK_INNER + 0.5, "kerb", 1.0
            yaw_offset = _kerbside_yaw(kind, side)
            support = rd.SIDEWALK_HEIGHT
        else:
            lateral, strip, gap = rd.SIDEWALK_OUTER - 0.3 - max(size[:2]) / 2, "sidewalk", 0.6
            yaw_offset = rng.uniform(-np.pi, np.pi) if kind.name != "standing_person" else rng.choice([0.5, -0.5]) * np.pi
            support = rd.SIDEWALK_HEIGHT
        half = max(size[:2]) / 2
        if not self._reserve((strip, side), s, half, gap):
            return
        self.actors.append(Actor(len(self.actors), kind, size, self._colour(kind), s, side * lateral, yaw_offset,
                                 support))
        if kind.template in ("sign", "traffic_light"):
            self._add_support_pole(s, side * lateral, kind.elevation)

    def _add_support_pole(self, s, lateral, height):
        pole = KINDS["smallpole"]
        size = np.array([0.08, 0.08, height])
        self.actors.append(Actor(len(self.actors), pole, size, self._colour(pole), s, lateral, 0.0, rd.SIDEWALK_HEIGHT))


def _kerbside_yaw(kind: Kind, side: int) -> float:
    """Signs face the traffic of their side; lamp arms reach over the road."""
    if kind.template in ("sign", "traffic_light"):
        return np.pi if side < 0 else 0.0
    if kind.template == "lamp":
        return np.pi / 2 if side < 0 else -np.pi / 2
    return 0.0


def _structures(rng, road: rd.Road) -> list[Structure]:
    """Buildings and walls along both sides of the road."""
    out = []
    for side in (-1, 1):
        s = rng.uniform(0, 10)
        while s < road.length:
            if rng.random() < 0.2:
                template, length, depth, height = "wall", rng.uniform(8, 25), 0.3, rng.uniform(1.2, 2.2)
                setback = rng.uniform(0.3, 1.0)
                colour = (0.6, 0.58, 0.55)
            else:
                template, length, depth, height = "building", rng.uniform(10, 35), rng.uniform(8, 16), rng.uniform(5, 20)
                setback = rng.uniform(rd.BUILDING_SETBACK, 5.0)
                colour = tuple(PALETTES["facade"][rng.integers(len(PALETTES["facade"]))])
            s_mid = min(s + length / 2, road.length)
            xy, heading = road.place(s_mid, side * (rd.SIDEWALK_OUTER + setback + depth / 2))
            out.append(Structure(template, np.array([xy[0], xy[1], height / 2]), float(heading),
                                 np.array([length, depth, height]), colour))
            s += length + rng.uniform(2, 12)
    return out
