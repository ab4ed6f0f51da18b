"""Ray casting against a SceneMesh with open3d's RaycastingScene (Embree BVH)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from converters.synth.scene import SceneMesh


@dataclass(frozen=True)
class Hits:
    """Per ray: ``distance (N,)`` (inf for no hit), ``triangle (N,)`` int32 (-1 for no hit), ``barycentric (N, 2)``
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
        uv = scene.uv
        # Per triangle: uv of vertex 0 and the uv steps to vertices 1 and 2 (barycentric interpolation in 2 FMAs).
        self._uv_affine = np.concatenate([uv[:, 0], uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], 1).astype(np.float32)

    def cast(self, origins, directions) -> Hits:
        """Rays ``origins (N, 3)`` / unit ``directions (N, 3)`` in the scene's frame (relative to its origin)."""
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        return self._cast(rays)

    def cast_from(self, pose, directions) -> tuple[Hits, np.ndarray]:
        """Rays from the origin of ``pose`` (4x4, sensor -> scene frame) along ``directions (N, 3)`` (float32,
        sensor frame) -> hits and the directions in the scene frame ``(N, 3)``."""
        affine = np.zeros((6, 4), np.float32)      # one pass: [origin | rotated direction] per ray
        affine[:3, 3] = pose[:3, 3]
        affine[3:, :3] = pose[:3, :3]
        rays = cv2.transform(directions.reshape(-1, 1, 3), affine).reshape(-1, 6)
        return self._cast(rays), rays[:, 3:]

    def _cast(self, rays) -> Hits:
        directions = rays[:, 3:]
        answer = self._rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
        # open3d's INVALID_ID (2^32 - 1, no hit) reads as -1 in int32.
        triangle = answer["primitive_ids"].numpy().view(np.int32)
        normal = answer["primitive_normals"].numpy()
        away = np.einsum("ij,ij->i", normal, directions) > 0
        np.negative(normal, out=normal, where=away[:, None])
        return Hits(distance=answer["t_hit"].numpy(), triangle=triangle, barycentric=answer["primitive_uvs"].numpy(),
                    normal=normal)

    def interpolate_uv(self, hits: Hits, rows=None) -> np.ndarray:
        """Texture coordinates ``(n, 2)`` at the hit points ``rows`` (default: all; zeros where nothing was hit)."""
        rows = slice(None) if rows is None else rows
        triangle = hits.triangle[rows]
        affine = np.take(self._uv_affine, np.maximum(triangle, 0), axis=0)
        b = hits.barycentric[rows]
        out = affine[:, 0:2] + b[:, 0:1] * affine[:, 2:4] + b[:, 1:2] * affine[:, 4:6]
        out[triangle < 0] = 0.0
        return out
