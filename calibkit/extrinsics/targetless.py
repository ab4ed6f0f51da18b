"""Targetless refinement of ``T_camera<-lidar`` on ordinary driving frames (issue #7), any camera model.

Edges objective (default): LiDAR depth/reflectance edge points (``edges.lidar_edges``) projected through the true
camera model (rays beyond 90 deg included) should land on image edges; the residual of point i is
``w_i * D(project(R p_i + t))`` with ``D`` the capped, smoothed distance map of the image's Canny edges, sampled
bilinearly.  ``scipy.optimize.least_squares`` runs a coarse-to-fine schedule (large cap and blur first, rotation
only, to widen the basin) from the ``--init`` guess.  The cameras of a rig are fitted on the same frames, each
with its own 6-DoF to the LiDAR (the reference); their residuals share no parameter, so each camera is its own
least-squares problem.  ``objective="mi"`` maximises the mutual information of LiDAR reflectance and image grey
level instead (``mutual_information.refine``); the edge residual then gives only the uncertainty.

Standard deviations: edge residuals are correlated along each edge, across consecutive frames (which see the same
objects) and within a region of the image (the same objects, the same part of the lens model), so the Jacobian
estimate, which treats them as independent, is several times too small.  The covariance is instead the sum of two
delete-a-group jackknives, leaving out in turn a block of consecutive frames and a region of the image (azimuth
sector x inner/outer ring about the image centre), each refit warm-started from the solution; the sum is the
two-way clustered variance of Cameron, Gelbach and Miller (2011) without its (subtracted) intersection term, so
on the safe side.  The scaled Jacobian estimate is a floor.  Per frame the report gives the mean edge distance
(px) at the start and at the solution and that frame's own solution's offset (the consistency figure); a scene
without structure is an error, a weakly constrained one a note.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.cli_support import UserError
from calibkit.extrinsics import edges, mutual_information
from calibkit.extrinsics.frames import read_image, read_scan
from calibkit.extrinsics.problem import ExtrinsicRequest, ExtrinsicResult

# (cap, blur) in px at a 1400-px-wide image, and the free parameters: the coarse stages turn the camera only (a
# blurred edge map barely fixes the translation, which would drift), the fine ones free all six
STAGES = ((32.0, 8.0, 3), (16.0, 4.0, 3), (8.0, 2.0, 6), (4.0, 1.0, 6))
ROBUST_SCALE = 0.25            # soft-L1 loss scale as a fraction of the stage's cap (wrong matches count less)
ITERATIONS = 50                # function evaluations per stage
SINGULAR = 1e-8                # smallest / largest curvature of the edge residual below which a direction is free
STEP = 1e-4                    # forward-difference step: rad and metres
MAX_POINTS_PER_FRAME = 800     # edge points kept per frame and camera (an even stride through the scan order)
MIN_POINTS_PER_FRAME = 100     # LiDAR edge points in view per frame (on average) below which nothing is determined
MAX_MOVE_DEG, MAX_MOVE_M = 3.0, 0.25   # a solution this far from --init left the start's basin
MATCH_PX = 4.0                 # an edge point within this distance (px at 1400 px width) of an image edge matches
MIN_MATCHED = 0.25             # fraction of the points that must match at the solution
JACKKNIFE_ITERATIONS = 6       # function evaluations of each warm-started jackknife refit
FRAME_BLOCKS = 10              # blocks of consecutive frames left out in turn
SECTORS = 8                    # azimuth sectors about the image centre (each split at the median radius) left out
REPORT_CAP_PX = 32.0           # distance cap (px at 1400 px width) of the reported per-frame edge distances
WEAK_ROTATION_DEG, WEAK_TRANSLATION_M = 0.3, 0.03
OBJECTIVES = ("edges", "mi")


@dataclass(frozen=True)
class CameraData:
    """One camera's observations over F frames."""
    model: object
    initial: np.ndarray            # (4, 4) T_camera<-lidar start
    points: np.ndarray             # (M, 3) LiDAR edge points in view at the start
    weights: np.ndarray            # (M,)
    frame: np.ndarray              # (M,) frame index of each point
    distance: np.ndarray           # (F, h, w) float32 distance (px) to the nearest image edge
    names: tuple[str, ...]         # (F,) frame names


def apply(vector: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """4x4 ``[exp(dr) R0 | t0 + dt]`` for ``vector = (dr (3,) rad about the camera axes, dt (3,) m)``."""
    out = initial.copy()
    out[:3, :3] = Rotation.from_rotvec(vector[:3]).as_matrix() @ initial[:3, :3]
    out[:3, 3] = initial[:3, 3] + vector[3:]
    return out


def project(model, transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pixels ``(M, 2)`` of LiDAR points ``(M, 3)``, NaN where the model cannot project them."""
    pixels, _ = model.project(points @ transform[:3, :3].T + transform[:3, 3])
    return np.asarray(pixels, dtype=float)


def distance_maps(camera: CameraData, cap_px: float, blur_px: float) -> np.ndarray:
    """``(F, h, w)`` capped, smoothed distance maps of the camera's frames."""
    return np.stack([edges.smoothed(distance, cap_px, blur_px) for distance in camera.distance])


def edge_distances(camera: CameraData, maps: np.ndarray, transform: np.ndarray, cap_px: float,
                   select: np.ndarray | None = None) -> np.ndarray:
    """Distance-map value (px) ``(M,)`` at each projected edge point (``cap_px`` outside the image)."""
    index = slice(None) if select is None else select
    pixels = project(camera.model, transform, camera.points[index])
    return edges.sample(maps, camera.frame[index], pixels, cap_px)


def _residual(camera, maps, cap, select, vector):
    """Weighted edge distances ``(M,)`` of the selected points under the increment ``vector`` ``(6,)``."""
    return camera.weights[select] * edge_distances(camera, maps, apply(vector, camera.initial), cap, select)


def _jacobian(camera, maps, cap, select, vector):
    """Forward-difference Jacobian ``(M, 6)`` with an absolute step (rad, m)."""
    base = _residual(camera, maps, cap, select, vector)
    return np.stack([(_residual(camera, maps, cap, select, vector + STEP * np.eye(6)[k]) - base) / STEP
                     for k in range(6)], axis=1)


def _fit(camera, vector, maps, cap, select, iterations, free=6):
    """One least-squares stage over the first ``free`` (3: rotation, 6: all) entries of one camera's increment
    ``(6,)``; returns the new increment ``(6,)``."""
    args = (camera, maps, cap, select)

    def full(x):
        return np.concatenate([x, vector[free:]])

    result = least_squares(lambda x: _residual(*args, full(x)), vector[:free],
                           jac=lambda x: _jacobian(*args, full(x))[:, :free], method="trf", x_scale=0.01,
                           loss="soft_l1", f_scale=ROBUST_SCALE * cap, max_nfev=iterations)
    return full(result.x)


def _covariance(jac: np.ndarray, residual: np.ndarray) -> np.ndarray | None:
    """(6, 6) covariance from one camera's Jacobian block ``(M, 6)`` and residuals ``(M,)``; None where the
    residual has (almost) no curvature in some direction (rotation weighed at 10 m lever arm against metres)."""
    scaled = jac * np.r_[[0.1] * 3, [1.0] * 3]
    eigen = np.linalg.eigvalsh(scaled.T @ scaled)
    if eigen[0] <= SINGULAR * max(eigen[-1], 1e-300):
        return None
    sigma2 = float(residual @ residual) / max(len(residual) - 6, 1)
    return np.linalg.inv(jac.T @ jac) * sigma2


def _load(request: ExtrinsicRequest, with_appearance: bool):
    """Edge points (kept where the start projects them into the image) and image distance maps per camera, and
    with ``with_appearance`` every scan point in view with its reflectance and the grey images (MI)."""
    scans = [read_scan(frame.scan) for frame in request.frames]
    scan_edges = [edges.lidar_edges(scan.points, scan.intensity) for scan in scans]
    top = max(float(np.percentile(np.concatenate([scan.intensity for scan in scans]), 99)), 1e-9)
    cameras, appearances = [], []
    for c, camera in enumerate(request.cameras):
        masks, greys, points, weights, frame_index, cloud = [], [], [], [], [], ([], [], [])
        blank = np.zeros((1, camera.model.height, camera.model.width))
        for f, (frame, scan, lidar) in enumerate(zip(request.frames, scans, scan_edges)):
            image = read_image(frame.images[c], camera.model)
            masks.append(edges.image_edges(image))
            inside = _in_view(camera, blank, lidar.points)
            inside = inside[::max(1, -(-len(inside) // MAX_POINTS_PER_FRAME))]
            points.append(lidar.points[inside])
            weights.append(lidar.weights[inside])
            frame_index.append(np.full(len(inside), f))
            if with_appearance:
                greys.append(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255)
                seen = _in_view(camera, blank, scan.points)
                for store, values in zip(cloud, (scan.points[seen], np.clip(scan.intensity[seen] / top, 0, 1),
                                                 np.full(len(seen), f))):
                    store.append(values)
        cameras.append(CameraData(camera.model, camera.initial, np.concatenate(points), np.concatenate(weights),
                                  np.concatenate(frame_index), np.stack([edges.distance_map(mask) for mask in masks]),
                                  tuple(frame.name for frame in request.frames)))
        if with_appearance:
            appearances.append(mutual_information.Appearance(*(np.concatenate(v) for v in cloud), np.stack(greys)))
    return cameras, appearances


def _in_view(camera, blank: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Indices of ``points`` ``(N, 3)`` that the starting pose projects into the image (``blank`` (1, h, w))."""
    pixels = project(camera.model, camera.initial, points)
    return np.nonzero(np.isfinite(edges.sample(blank, np.zeros(len(pixels), int), pixels, np.nan)))[0]


def _check_structure(name: str, camera: CameraData) -> None:
    edge_pixels, need = int(np.sum(camera.distance == 0)), MIN_POINTS_PER_FRAME * len(camera.names)
    if len(camera.points) < need or edge_pixels < need:
        raise UserError(f"targetless: camera {name}: the scene lacks structure ({len(camera.points)} LiDAR edge "
                        f"points in view, {edge_pixels} image edge pixels over {len(camera.names)} "
                        f"frames; at least {need} of each are needed)")


def _single_frames(camera, vector, maps, cap):
    """Each frame's own solution minus the joint one: ``(F, 6)`` increments (NaN: too few points)."""
    rows = []
    for f in range(len(camera.names)):
        select = np.nonzero(camera.frame == f)[0]
        rows.append(_fit(camera, vector, maps, cap, select, 6) - vector if len(select) >= 12 else np.full(6, np.nan))
    return np.array(rows).reshape(-1, 6)


def frame_blocks(camera: CameraData) -> np.ndarray:
    """``(M,)`` label of each edge point: its block of consecutive frames (``FRAME_BLOCKS`` at most)."""
    frames = len(camera.names)
    sizes = [len(block) for block in np.array_split(np.arange(frames), min(frames, FRAME_BLOCKS))]
    return np.repeat(np.arange(len(sizes)), sizes)[camera.frame]


def image_regions(camera: CameraData) -> np.ndarray:
    """``(M,)`` label of each edge point: its image region at the start (``SECTORS`` azimuth sectors about the image
    centre, each split into inner and outer at the points' median radius)."""
    _, height, width = camera.distance.shape
    offset = project(camera.model, camera.initial, camera.points) - [(width - 1) / 2, (height - 1) / 2]
    sector = np.floor((np.arctan2(offset[:, 1], offset[:, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(int)
    radius = np.hypot(offset[:, 0], offset[:, 1])
    return 2 * np.minimum(sector, SECTORS - 1) + (radius > np.median(radius))


def jackknife(camera: CameraData, vector: np.ndarray, maps: np.ndarray, cap: float, groups: np.ndarray) -> np.ndarray:
    """(6, 6) delete-a-group jackknife covariance of the increment ``vector`` (6,) over the labels ``groups``
    (M,): ``(G - 1) / G * sum_g (v_g - mean)(v_g - mean)^T`` with ``v_g`` refitted without group g."""
    labels = np.unique(groups)
    if len(labels) < 2:
        return np.zeros((6, 6))
    rows = np.array([_fit(camera, vector, maps, cap, np.nonzero(groups != g)[0], JACKKNIFE_ITERATIONS)
                     for g in labels])
    centred = rows - rows.mean(axis=0)
    return (len(labels) - 1) / len(labels) * centred.T @ centred


def refine(cameras: list[CameraData], names, objective: str = "edges", appearances=None) -> list[ExtrinsicResult]:
    """Refinement of every camera of a rig from its ``initial`` on the same frames (each its own 6-DoF to the
    LiDAR, the rig's reference); one result per camera (``names`` label the errors).  ``objective="mi"`` needs one
    ``mutual_information.Appearance`` per camera; its edge residual then only gives the uncertainty."""
    results = []
    for c, camera in enumerate(cameras):
        scale = camera.distance.shape[2] / 1400.0
        select = np.arange(len(camera.points))
        vector = np.zeros(6)
        if objective == "mi":
            vector = mutual_information.refine(
                lambda increment, points: project(camera.model, apply(increment, camera.initial), points),
                appearances[c])
        for cap, blur, free in STAGES if objective == "edges" else STAGES[-1:]:
            maps = distance_maps(camera, cap * scale, blur * scale)
            if objective == "edges":
                vector = _fit(camera, vector, maps, cap * scale, select, ITERATIONS, free)
        covariance = _covariance(_jacobian(camera, maps, cap * scale, select, vector),
                                 _residual(camera, maps, cap * scale, select, vector))
        if covariance is None:
            raise UserError(f"targetless: camera {names[c]}: the edges leave a direction of the pose undetermined "
                            f"(no curvature of the edge residual; the scene lacks structure across the view)")
        clustered = sum(jackknife(camera, vector, maps, cap * scale, groups)
                        for groups in (frame_blocks(camera), image_regions(camera)))
        std = np.sqrt(np.maximum(np.diag(clustered), np.diag(covariance)))
        results.append(_result(camera, vector, std, scale, _single_frames(camera, vector, maps, cap * scale)))
    return results


def _result(camera, vector, std, scale, offsets) -> ExtrinsicResult:
    transform = apply(vector, camera.initial)
    cap = REPORT_CAP_PX * scale
    raw_map = distance_maps(camera, cap, 0.0)
    start = edge_distances(camera, raw_map, camera.initial, cap)
    final = edge_distances(camera, raw_map, transform, cap)
    frames = len(camera.names)
    spread = np.sqrt(np.nanmean(offsets ** 2, axis=0) / frames)  # (6,) of the mean over frames
    rotation_std, translation_std = np.degrees(std[:3]), std[3:]
    rotation_off = np.degrees(np.linalg.norm(offsets[:, :3], axis=1))
    translation_off = np.linalg.norm(offsets[:, 3:], axis=1)
    per_frame = []
    for f, name in enumerate(camera.names):
        mine = camera.frame == f
        per_frame.append({"frame": name, "edge_points": int(mine.sum()),
                          "start_edge_distance_px": float(np.mean(start[mine])) if mine.any() else None,
                          "edge_distance_px": float(np.mean(final[mine])) if mine.any() else None,
                          "single_frame_rotation_deg": _finite(rotation_off[f]),
                          "single_frame_translation_m": _finite(translation_off[f])})
    notes = []
    matched = float(np.mean(final < MATCH_PX * scale))
    if matched < MIN_MATCHED:
        notes.append(f"only {100 * matched:.0f}% of the LiDAR edge points end on image edges: the fit is not "
                     f"trustworthy (poor start or little structure)")
    if rotation_std.max() > WEAK_ROTATION_DEG or translation_std.max() > WEAK_TRANSLATION_M:
        notes.append(f"weakly constrained: rotation std up to {rotation_std.max():.2f} deg, translation std up to "
                     f"{100 * translation_std.max():.1f} cm (edges do not fix every direction)")
    moved_deg, moved_m = np.degrees(np.linalg.norm(vector[:3])), np.linalg.norm(vector[3:])
    if moved_deg > MAX_MOVE_DEG or moved_m > MAX_MOVE_M:
        notes.append(f"the fit moved {moved_deg:.1f} deg, {100 * moved_m:.0f} cm from --init, beyond the few degrees "
                     f"and ~10 cm the method starts from: likely a wrong optimum, check the overlays")
    bias = np.abs(np.nanmean(offsets, axis=0))
    if np.any(bias > 3 * spread + np.r_[[np.radians(0.02)] * 3, [0.002] * 3]):
        notes.append(f"the single-frame edge solutions sit {np.degrees(np.linalg.norm(bias[:3])):.2f} deg, "
                     f"{100 * np.linalg.norm(bias[3:]):.1f} cm from this solution on average: it is not the edge "
                     f"optimum (the objective disagrees with the image edges)")
    weights = camera.weights
    rms = float(np.sqrt(np.sum(weights * final ** 2) / np.sum(weights)))
    return ExtrinsicResult(transform, rotation_std, translation_std, rms, "px", per_frame, notes)


def _finite(value: float):
    return float(value) if np.isfinite(value) else None


def solve(request: ExtrinsicRequest) -> list[ExtrinsicResult]:
    """Targetless fit of every camera of ``request`` over its frames (each camera needs ``--init``)."""
    if not request.frames:
        raise UserError("--lidar and --images: the targetless method needs driving frames (scans and images)")
    for camera in request.cameras:
        if camera.initial is None:
            raise UserError(f"--init: the targetless method needs --init for camera {camera.name} (a starting pose "
                            f"x,y,z,roll,pitch,yaw of the camera in the LiDAR frame, metres and degrees)")
    objective = request.objective
    if objective not in OBJECTIVES:
        raise UserError(f"--objective: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
    cameras, appearances = _load(request, objective == "mi")
    for camera, data in zip(request.cameras, cameras):
        _check_structure(camera.name, data)
    return refine(cameras, [camera.name for camera in request.cameras], objective, appearances)
