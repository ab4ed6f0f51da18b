"""Demo of the camera layer: the packaged KITTI-360 rig, its cached ray tables and a field-of-view plot.

``python -m calibkit.demo --out demo-output`` writes ``fov.png`` (per-camera off-axis angle maps and the rig's
coverage of the ego sphere, x forward, y left, z up) and ``rig_summary.json``.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from calibkit.cli_support import ArgumentParser, atomic_write_text, run_cli
from calibkit.raytable import ray_table
from calibkit.rig import default_rig


def summarise(rig, tables):
    summary = {}
    for name, member in rig.items():
        table = tables[name]
        rays = table.rays[table.valid]
        angle = np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1)))
        axis = member.ego_from_camera[:3, 2]
        summary[name] = {
            "model": member.camera.model, "looks": member.looks, "image_size": list(member.camera.size),
            "valid_pixels_percent": round(100 * float(table.valid.mean()), 2),
            "field_of_view_deg": round(2 * float(angle.max()), 2),
            "beyond_90_deg_percent": round(100 * float(np.mean(angle > 90)), 2),
            "optical_axis_ego_flu": [round(float(a), 4) for a in axis],
        }
    return summary


def plot(rig, tables, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(15, 4.8), constrained_layout=True)
    grid = figure.add_gridspec(1, 3, width_ratios=[1, 1, 2])
    for column, (name, member) in enumerate(rig.items()):
        axes = figure.add_subplot(grid[0, column])
        table = tables[name]
        angle = np.degrees(np.arccos(np.clip(table.rays[..., 2], -1, 1)))
        angle = np.where(table.valid, angle, np.nan)
        image = axes.imshow(angle, cmap="viridis", vmin=0, vmax=120)
        contours = axes.contour(angle, levels=[30, 60, 90, 100, 110], colors="white", linewidths=0.8)
        axes.clabel(contours, fmt="%d°", fontsize=7)
        axes.set_title(f"{name} (looks {member.looks})\noff-axis angle", fontsize=10)
        axes.set_xlabel("u (column) [px]")
        axes.set_ylabel("v (row) [px]")
        figure.colorbar(image, ax=axes, shrink=0.8, pad=0.02, label="off-axis angle (deg)")
    axes = figure.add_subplot(grid[0, 2])
    azimuth_edges, elevation_edges = np.linspace(-180, 180, 361), np.linspace(-90, 90, 181)
    coverage = np.zeros((180, 360), dtype=int)
    for bit, (name, member) in enumerate(rig.items()):
        table = tables[name]
        ego = table.rays[::2, ::2][table.valid[::2, ::2]].astype(np.float64) @ member.ego_from_camera[:3, :3].T
        azimuth = np.degrees(np.arctan2(ego[:, 1], ego[:, 0]))
        elevation = np.degrees(np.arcsin(np.clip(ego[:, 2], -1, 1)))
        seen, _, _ = np.histogram2d(elevation, azimuth, bins=(elevation_edges, azimuth_edges))
        coverage |= (seen > 0).astype(int) << bit
    from matplotlib.colors import ListedColormap

    names = list(rig)
    colours = ListedColormap(["#f2f2f2", "tab:blue", "tab:orange", "tab:green"])
    axes.imshow(coverage, extent=(-180, 180, -90, 90), origin="lower", cmap=colours, vmin=-0.5, vmax=3.5,
                aspect="auto")
    axes.set_xlim(180, -180)
    axes.set_xlabel("azimuth in the ego frame [deg] (0 = forward, +90 = left)")
    axes.set_ylabel("elevation [deg]")
    axes.set_title("rig coverage of the ego sphere")
    from matplotlib.patches import Patch

    axes.legend(handles=[Patch(color="tab:blue", label=names[0]), Patch(color="tab:orange", label=names[1]),
                         Patch(color="tab:green", label="both"), Patch(color="#f2f2f2", label="unseen")],
                loc="lower right", fontsize=8)
    axes.grid(alpha=0.3)
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _main(argv=None) -> int:
    parser = ArgumentParser(prog="python -m calibkit.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="demo-output", help="output folder (default demo-output)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("[1/3] loading the packaged KITTI-360 rig (image_02 looks left, image_03 looks right)")
    rig = default_rig()
    print("[2/3] building the per-pixel ray tables (cached per calibration)")
    tables = {}
    for name, member in rig.items():
        start = time.perf_counter()
        tables[name] = ray_table(member.camera)
        print(f"      {name}: {member.camera.model} {member.camera.width}x{member.camera.height} "
              f"in {time.perf_counter() - start:.2f} s")
    print("[3/3] writing the field-of-view plot")
    summary = summarise(rig, tables)
    plot(rig, tables, out / "fov.png")
    atomic_write_text(out / "rig_summary.json", json.dumps(summary, indent=2) + "\n")
    for name, entry in summary.items():
        print(f"      {name}: field of view {entry['field_of_view_deg']:.1f} deg, "
              f"{entry['beyond_90_deg_percent']:.1f} % of valid pixels see beyond 90 deg")
    print(f"done: {out / 'fov.png'} and {out / 'rig_summary.json'}")
    return 0


def main(argv=None) -> int:
    return run_cli("calibkit-demo", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
