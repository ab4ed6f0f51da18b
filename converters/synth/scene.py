"""Triangle soup of the world at one instant, ready for ray casting.

Coordinates are the local world frame minus ``origin`` (so float32 keeps millimetre precision).  Per triangle:
material index, linear RGB colour, owner (actor index >= 0, ``SCENERY`` or ``EGO``) and per-vertex texture
coordinates ``uv`` in metres (road: arc length and lateral offset; elsewhere the face's own axes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converters.synth import road as rd
from converters.synth.geometry import rotation_z
from converters.synth.materials import BASE_COLOURS, INSTANCE_COLOURED, MATERIAL_INDEX
from converters.synth.meshes import template
from converters.synth.world import EGO_REAR_OVERHANG, EGO_SIZE, SCENERY_RADIUS, World

SCENERY = -1
EGO = -2
GROUND_HALF_SIZE = 5000.0
GROUND_Z = -0.02          # terrain plane, just below the road surface (z = 0)


@dataclass(frozen=True)
class SceneMesh:
    vertices: np.ndarray      # (T, 3, 3) float32, relative to origin
    material: np.ndarray      # (T,) int16
    colour: np.ndarray        # (T, 3) float32
    owner: np.ndarray         # (T,) int32
    uv: np.ndarray            # (T, 3, 2) float32
    origin: np.ndarray        # (3,) float64 local-world position of the coordinate origin


def _soup(vertices, material, colour, owner, uv):
    return {"vertices": vertices, "material": material, "colour": colour, "owner": owner, "uv": uv}


def _concat(parts):
    return {key: np.concatenate([p[key] for p in parts], 0) for key in parts[0]}


def _face_uv(local_vertices):
    """Texture coordinates ``(T, 3, 2)`` of triangles in an object's (scaled, unrotated) frame: the two axes
    spanning each face, measured from the object's bottom for the vertical one."""
    normal = np.cross(local_vertices[:, 1] - local_vertices[:, 0], local_vertices[:, 2] - local_vertices[:, 0])
    axis = np.argmax(np.abs(normal), -1)
    u_axis = np.where(axis == 0, 1, 0)
    v_axis = np.where(axis == 2, 1, 2)
    u = np.take_along_axis(local_vertices, u_axis[:, None, None].repeat(3, 1), 2)[..., 0]
    v = np.take_along_axis(local_vertices, v_axis[:, None, None].repeat(3, 1), 2)[..., 0]
    return np.stack([u, v], -1)


def placed_template(name, size, centre, yaw, colour, owner):
    """Mesh template scaled to ``size (3,)`` and placed at ``centre (3,)`` with ``yaw``."""
    tpl = template(name)
    local = tpl.vertices * np.asarray(size)
    uv = _face_uv(local + np.array([0, 0, size[2] / 2]))
    world = local @ rotation_z(yaw).T + np.asarray(centre)
    colours = np.where(INSTANCE_COLOURED[tpl.material][:, None], np.asarray(colour, np.float32),
                       BASE_COLOURS[tpl.material])
    return _soup(world, tpl.material, colours, np.full(len(tpl.material), owner, np.int32), uv)


def _ribbon(road: rd.Road, s, lat_a, lat_b, z_a, z_b, material, uv_mode):
    """Strip between two (lateral, height) profiles along arc lengths ``s (N,)`` -> 2(N-1) triangles."""
    xa, _ = road.place(s, np.full_like(s, lat_a))
    xb, _ = road.place(s, np.full_like(s, lat_b))
    a = np.concatenate([xa, np.full((len(s), 1), z_a)], 1)
    b = np.concatenate([xb, np.full((len(s), 1), z_b)], 1)
    tri1 = np.stack([a[:-1], b[:-1], a[1:]], 1)
    tri2 = np.stack([b[:-1], b[1:], a[1:]], 1)
    if uv_mode == "road":
        ua = np.stack([s, np.full_like(s, lat_a)], -1)
        ub = np.stack([s, np.full_like(s, lat_b)], -1)
    else:   # along-road distance and height / lateral on the face
        second = (lat_a, lat_b) if z_a == z_b else (z_a, z_b)
        ua = np.stack([s, np.full_like(s, second[0])], -1)
        ub = np.stack([s, np.full_like(s, second[1])], -1)
    uv = np.concatenate([np.stack([ua[:-1], ub[:-1], ua[1:]], 1), np.stack([ub[:-1], ub[1:], ua[1:]], 1)], 0)
    vertices = np.concatenate([tri1, tri2], 0)
    mat = np.full(len(vertices), MATERIAL_INDEX[material], np.int16)
    return _soup(vertices, mat, BASE_COLOURS[mat], np.full(len(vertices), SCENERY, np.int32), uv)


def static_scenery(world: World):
    """Road, sidewalks with kerbs and buildings of the whole world (cached on the world)."""
    if "scenery" in world._cache:
        return world._cache["scenery"]
    road = world.road
    s = road.s
    h = rd.SIDEWALK_HEIGHT
    parts = [_ribbon(road, s, -rd.ROAD_HALF_WIDTH, rd.ROAD_HALF_WIDTH, 0.0, 0.0, "road", "road")]
    for side in (-1, 1):
        inner, outer = side * rd.SIDEWALK_INNER, side * rd.SIDEWALK_OUTER
        parts += [_ribbon(road, s, inner, outer, h, h, "sidewalk", "face"),
                  _ribbon(road, s, inner, inner, 0.0, h, "kerb", "face"),
                  _ribbon(road, s, outer, outer, GROUND_Z, h, "kerb", "face")]
    for st in world.structures:
        parts.append(placed_template(st.template, st.size, st.centre, st.yaw, st.colour, SCENERY))
    scenery = _concat(parts)
    scenery["centroid"] = scenery["vertices"].mean(1)
    world._cache["scenery"] = scenery
    return scenery


def _actor_mesh(world: World, actor):
    """The actor's triangle soup in its own box frame (centre at the origin, heading +x), cached on the world."""
    key = ("actor", actor.index)
    if key not in world._cache:
        world._cache[key] = placed_template(actor.kind.template, actor.size, np.zeros(3), 0.0, actor.colour,
                                            actor.index)
    return world._cache[key]


def _ground(origin):
    half = GROUND_HALF_SIZE
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) + origin[:2]
    corners = np.concatenate([corners, np.full((4, 1), GROUND_Z)], 1)
    quad = corners[[[0, 1, 2], [0, 2, 3]]]
    mat = np.full(2, MATERIAL_INDEX["terrain"], np.int16)
    uv = quad[..., :2].copy()
    return _soup(quad, mat, BASE_COLOURS[mat], np.full(2, SCENERY, np.int32), uv)


def build_scene(world: World, frame: int, include_ego_body: bool = True, radius: float = SCENERY_RADIUS) -> SceneMesh:
    """The world at ``world.times[frame]`` as a SceneMesh centred on the ego vehicle origin."""
    t = float(world.times[frame])
    ego = world.ego_pose(t)
    origin = ego[:3, 3].copy()
    scenery = static_scenery(world)
    near = np.linalg.norm(scenery["centroid"][:, :2] - origin[:2], axis=1) < radius
    parts = [{k: v[near] for k, v in scenery.items() if k != "centroid"}, _ground(origin)]
    centres, yaws, _ = world.actor_states(t)
    for actor, centre, yaw in zip(world.actors, centres, yaws):
        if np.linalg.norm(centre[:2] - origin[:2]) < radius:
            local = _actor_mesh(world, actor)
            parts.append(dict(local, vertices=local["vertices"] @ rotation_z(yaw).T + centre))
    if include_ego_body:
        parts.append(ego_body(ego))
    return scene_mesh(_concat(parts), origin)


def ego_body(pose_vehicle):
    """Triangle soup of the ego body placed with the (z-up) vehicle pose ``pose_vehicle (4, 4)``."""
    length, width, height = EGO_SIZE
    centre_vehicle = np.array([length / 2 - EGO_REAR_OVERHANG, 0.0, height / 2])
    centre = pose_vehicle[:3, :3] @ centre_vehicle + pose_vehicle[:3, 3]
    yaw = float(np.arctan2(pose_vehicle[1, 0], pose_vehicle[0, 0]))
    return placed_template("ego", EGO_SIZE, centre, yaw, (0.75, 0.75, 0.77), EGO)


def scene_mesh(soup, origin) -> SceneMesh:
    """SceneMesh of a triangle soup, coordinates relative to ``origin (3,)``."""
    origin = np.asarray(origin, dtype=np.float64)
    return SceneMesh(vertices=(soup["vertices"] - origin).astype(np.float32), material=soup["material"],
                     colour=soup["colour"].astype(np.float32), owner=soup["owner"], uv=soup["uv"].astype(np.float32),
                     origin=origin)
