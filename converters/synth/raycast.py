"""Ray casting against a SceneMesh with open3d's RaycastingScene (Embree BVH)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from converters.synth.scene import SceneMesh


@dataclass(frozen=True)
class Hits:
    """Per ray: ``distance (N,)`` (inf for no hit), ``triangle (N,)`` (-1 for no hit), ``barycentric (N, 2)``
    (open3d primitive uv: weights of vertices 1 and 2) and unit face ``normal (N, 3)`` facing the ray."""

    distance: np.ndarray
    triangle: np.ndarray
    barycentric: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.triangle >= 0


class Caster:
    """Builds the BVH of a scene once and casts any number of ray batches against it."""

    def __init__(self, scene: SceneMesh):
        self.scene = scene
        count = len(scene.vertices)
        self._rc = o3d.t.geometry.RaycastingScene()
        self._rc.add_triangles(o3d.core.Tensor(np.ascontiguousarray(scene.vertices.reshape(-1, 3))),
                               o3d.core.Tensor(np.arange(3 * count, dtype=np.uint32).reshape(count, 3)))

    def cast(self, origins, directions) -> Hits:
        """Rays ``origins (N, 3)`` / unit ``directions (N, 3)`` in the scene's frame (relative to its origin)."""
        directions = np.asarray(directions, np.float32)
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        answer = self._rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
        distance = answer["t_hit"].numpy()
        hit = np.isfinite(distance)
        triangle = answer["primitive_ids"].numpy().astype(np.int64)
        triangle[~hit] = -1
        normal = answer["primitive_normals"].numpy()
        normal *= np.where(np.einsum("ij,ij->i", normal, directions) > 0, -1.0, 1.0).astype(np.float32)[:, None]
        return Hits(distance=distance, triangle=triangle, barycentric=answer["primitive_uvs"].numpy(), normal=normal)

    def interpolate_uv(self, hits: Hits, rows=None) -> np.ndarray:
        """Texture coordinates ``(n, 2)`` at the hit points ``rows`` (default: all; zeros where nothing was hit)."""
        rows = slice(None) if rows is None else rows
        triangle = hits.triangle[rows]
        uv = self.scene.uv[np.maximum(triangle, 0)]
        b = hits.barycentric[rows]
        out = uv[:, 0] + b[:, 0:1] * (uv[:, 1] - uv[:, 0]) + b[:, 1:2] * (uv[:, 2] - uv[:, 0])
        out[triangle < 0] = 0.0
        return out
