"""Simulator benchmark: a 1400x1400 KITTI-360 fisheye frame and a 64-beam scan, each against the bare open3d
ray cast of every valid pixel's / beam's ray on the same BVH; optionally the 100-frame KITTI-360 replica (wall
time, CPU time and peak memory of the command).

    .venv/bin/python bench/synth.py [--full]
"""
from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import open3d as o3d


def best_of(function, repeats=3):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also time convertkit synth kitti360 --frames 100")
    args = parser.parse_args()
    from converters.synth.kitti360 import Kitti360Writer
    from converters.synth.lidar import simulate_scan
    from converters.synth.raycast import Caster
    from converters.synth.render import render
    from converters.synth.scene import build_scene

    writer = Kitti360Writer(seed=0, n_frames=2, scale=1.0)
    scene = build_scene(writer.world, 0)
    caster = Caster(scene)
    centres, _, _ = writer.world.actor_states(0.0)
    objects = int(np.sum(np.linalg.norm(centres[:, :2] - scene.origin[:2], axis=1) < 60))
    to_scene = np.eye(4)
    to_scene[:3, 3] = -scene.origin
    pose = to_scene @ writer.vehicle_pose(0) @ writer.rig.vehicle_from_pose @ writer.rig.pose_from_camera["image_02"]
    view = writer.views["image_02"]
    rng = np.random.default_rng(0)
    render_time = best_of(lambda: render(caster, pose, view, writer.world.sun_direction, rng))
    # Floor: every valid pixel's ray (the ego-body pixels included, which the renderer does not cast).
    directions = np.concatenate([view.cast_rays, view.ego_rays]) @ pose[:3, :3].T.astype(np.float32)
    rays = np.concatenate([np.broadcast_to(pose[:3, 3].astype(np.float32), directions.shape), directions], 1)
    tensor = o3d.core.Tensor(np.ascontiguousarray(rays, dtype=np.float32))
    floor = best_of(lambda: caster._rc.cast_rays(tensor))
    print(f"fisheye 1400x1400 frame, {objects} objects within 60 m: {render_time:.3f} s "
          f"(target 0.5 s); bare open3d cast {floor:.3f} s; ratio {render_time / floor:.2f}")

    velodyne = to_scene @ writer.velodyne_pose_local(0)
    scan_time = best_of(lambda: simulate_scan(caster, velodyne, writer.pattern, rng))
    origins, beams = writer.pattern.beam_geometry()
    dirs = beams.reshape(-1, 3) @ velodyne[:3, :3].T
    lidar_rays = np.concatenate([np.broadcast_to(velodyne[:3, 3], dirs.shape), dirs], 1).astype(np.float32)
    lidar_tensor = o3d.core.Tensor(np.ascontiguousarray(lidar_rays))
    lidar_floor = best_of(lambda: caster._rc.cast_rays(lidar_tensor))
    print(f"HDL-64E scan ({writer.pattern.beams}x{writer.pattern.columns} rays): {scan_time:.3f} s (target 0.2 s); "
          f"bare open3d cast {lidar_floor:.3f} s; ratio {scan_time / lidar_floor:.2f}")

    if args.full:
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "converters.cli", "synth", "kitti360", str(Path(folder) / "k"),
                            "--frames", "100", "--seed", "0", "--quiet"], check=True)
            total = time.perf_counter() - start
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        per_frame = render_time * 2 + scan_time
        print(f"convertkit synth kitti360 --frames 100: {total:.1f} s (target 120 s), CPU time "
              f"{usage.ru_utime + usage.ru_stime:.1f} s, peak memory {usage.ru_maxrss / 2 ** 20:.2f} GB (target 4 GB); "
              f"ratio to 100 x (2 renders + 1 scan) {total / (100 * per_frame):.2f}")


if __name__ == "__main__":
    main()
