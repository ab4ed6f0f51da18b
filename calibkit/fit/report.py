"""Calibration report: ``report.html`` with PNGs (per-view RMS, residual vectors, field-of-view coverage, corner
overlays, ray-angle curve) and the parameter table.  Pixels are each lens's upright pixels."""
from __future__ import annotations

import html
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from calibkit.cli_support import atomic_write_bytes, atomic_write_text  # noqa: E402
from calibkit.fit.dual import split_dual  # noqa: E402
from calibkit.fit.images import read_grey  # noqa: E402

OVERLAY_VIEWS = 4
WORST_VIEWS = 3
PERIPHERY_SHARE = 0.85  # corners reaching less than this share of the nominal half field of view ask for more
RESIDUAL_SCALE = 50.0  # arrows drawn this many times longer than the residual


def _save(figure, path) -> None:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    plt.close(figure)
    atomic_write_bytes(path, buffer.getvalue())


def _per_view(result, path):
    figure, axis = plt.subplots(figsize=(max(7, 0.25 * len(result.files)), 3.5))
    axis.bar(np.arange(len(result.files)), result.per_view_rms_px, color="tab:blue")
    axis.axhline(result.rms_px, color="k", lw=1, label=f"overall {result.rms_px:.3f} px")
    axis.set_xticks(np.arange(len(result.files)), [f.name for f in result.files], rotation=90, fontsize=7)
    axis.set(ylabel="RMS (px)", title=f"{result.name}: reprojection RMS per view")
    axis.legend()
    _save(figure, path)


def _residual_vectors(result, path):
    width, height = result.camera.size
    figure, axis = plt.subplots(figsize=(6, 6 * height / width))
    points, vectors = result.pixels.reshape(-1, 2), result.residuals.reshape(-1, 2)
    axis.quiver(points[:, 0], points[:, 1], vectors[:, 0], vectors[:, 1], np.linalg.norm(vectors, axis=1),
                angles="xy", scale_units="xy", scale=1 / RESIDUAL_SCALE, cmap="viridis")
    axis.set(xlim=(0, width), ylim=(height, 0), aspect="equal",
             title=f"{result.name}: residuals x{RESIDUAL_SCALE:g} (fitted - detected)")
    _save(figure, path)


def _coverage(result, path):
    rays, _ = result.camera.unproject(result.pixels.reshape(-1, 2))
    angle = np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1)))
    azimuth = np.arctan2(rays[:, 1], rays[:, 0])
    figure = plt.figure(figsize=(5, 5))
    axis = figure.add_subplot(projection="polar")
    axis.scatter(azimuth, angle, s=3, c="tab:red")
    axis.set_title(f"{result.name}: corners by off-axis angle (deg) and azimuth")
    _save(figure, path)


def _ray_angle(result, path):
    width, height = result.camera.size
    centre, valid = result.camera.project(np.array([0.0, 0.0, 1.0]))
    radius = np.linspace(0, np.hypot(width, height) / 2, 400)
    uv = np.stack([centre[0] + radius, np.full_like(radius, centre[1])], 1)
    rays, ok = result.camera.unproject(uv)
    figure, axis = plt.subplots(figsize=(6, 4))
    axis.plot(radius[ok], np.degrees(np.arccos(np.clip(rays[ok, 2], -1, 1))), label="fitted model")
    observed = np.linalg.norm(result.pixels.reshape(-1, 2) - centre, axis=1)
    axis.axvline(observed.max(), color="grey", ls="--", label="largest observed radius")
    axis.set(xlabel="radius from the principal point along +u (px)", ylabel="off-axis angle (deg)",
             title=f"{result.name}: ray angle")
    axis.legend()
    _save(figure, path)


def _overlays(result, path, dual_lens: str | None):
    count = min(OVERLAY_VIEWS, len(result.files))
    figure, axes = plt.subplots(1, count, figsize=(4 * count, 4), squeeze=False)
    for axis, file, corners in zip(axes[0], result.files, result.pixels):
        image = read_grey(file)
        if dual_lens is not None:
            image = split_dual(image)[dual_lens]
        axis.imshow(image, cmap="gray")
        axis.plot(corners[:, 0], corners[:, 1], "r.", ms=2)
        axis.plot(*corners[0], "go", ms=5)
        axis.set_title(file.name, fontsize=8)
        axis.axis("off")
    _save(figure, path)


def off_axis_deg(result) -> np.ndarray:
    """Off-axis angle (deg) of every kept corner's ray (K,)."""
    rays, _ = result.camera.unproject(result.pixels[result.kept])
    return np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1)))


def verdict(result, fov_deg: float) -> list[str]:
    """Short lines on one lens's fit: views used / given, RMS, worst views, coverage, whether to add views."""
    given = len(result.files) + len(result.rejected) + len({f for f, r in result.dropped if r.startswith("view")})
    worst = np.argsort(result.per_view_rms_px)[::-1][:WORST_VIEWS]
    reach = float(off_axis_deg(result).max())
    lines = [f"{len(result.files)} of {given} views used, RMS {result.rms_px:.3f} px"
             + ("" if result.order is None else f", order {result.order}"),
             "worst views: " + ", ".join(f"{result.files[v].name} {result.per_view_rms_px[v]:.3f} px" for v in worst),
             f"corners reach {reach:.0f} deg off axis of the nominal {fov_deg / 2:.0f} deg"]
    if reach < PERIPHERY_SHARE * fov_deg / 2:
        lines.append(f"add views with boards nearer the image-circle edge (beyond {reach:.0f} deg the model is "
                     "extrapolated)")
    return lines + list(result.notes)


def _list(items) -> str:
    return "<ul>" + "".join(f"<li>{html.escape(f.name)}: {html.escape(r)}</li>" for f, r in items) + "</ul>"


def write_report(out, model: str, results: list, rig: dict | None, progress: bool = False,
                 fov_deg: float = 200.0) -> None:
    """Write ``out/report.html`` and its PNGs for the lens ``results`` (pipeline.LensResult), a verdict first."""
    sections, summary = [], []
    for result in tqdm(results, desc="report", disable=None if progress else True):  # None: off unless a terminal
        summary.append(f"<li><b>{result.name}</b>: " + "; ".join(map(html.escape, verdict(result, fov_deg)))
                       + "</li>")
        dual_lens = None if result.name == "camera" else result.name
        plots = {"rms": _per_view, "residuals": _residual_vectors, "coverage": _coverage, "rays": _ray_angle}
        images = []
        for key, draw in plots.items():
            name = f"{result.name}_{key}.png"
            draw(result, out / name)
            images.append(name)
        overlay = f"{result.name}_corners.png"
        _overlays(result, out / overlay, dual_lens)
        images.append(overlay)
        values = result.camera.parameters()
        rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v))}</td></tr>"
                       for k, v in values.items())
        std = "".join(f"<tr><td>{n}</td><td>{s:.3g}</td></tr>" for n, s in zip(result.parameter_names,
                                                                               result.parameter_std))
        status = "converged" if result.converged else "<b>DID NOT CONVERGE</b>"
        flagged = ", ".join(f.name for f in result.outlier_views) or "none"
        methods = {m: result.methods.count(m) for m in sorted(set(result.methods))}
        sections.append(
            f"<h2>{result.name} ({model}{'' if result.order is None else f', order {result.order}'})</h2>"
            f"<p>{status}; {len(result.files)} views used (corners refined on the fitted model), RMS "
            f"{result.rms_px:.4f} px; detection methods {methods}; views still beyond the outlier rule: {flagged}; "
            f"corners still beyond it: {len(result.outlier_corners)}</p>"
            f"<h3>removed by the outlier rules ({len(result.dropped)})</h3>{_list(result.dropped)}"
            f"<h3>parameters</h3><table>{rows}</table><h3>standard deviations</h3>"
            f"<table>{std}</table>" + "".join(f'<p><img src="{n}"></p>' for n in images)
            + f"<h3>images without a usable board ({len(result.rejected)})</h3>{_list(result.rejected)}")
    if rig is not None:
        summary.append(f"<li><b>rig</b>: {html.escape(rig['source'])}</li>")
        sections.append(f"<h2>rig</h2><pre>{html.escape(str(rig))}</pre>")
    _write_page(out, "<h2>verdict</h2><ul>" + "".join(summary) + "</ul>" + "".join(sections))


def write_failure_report(out, detections: dict, needed: int) -> None:
    """``out/report.html`` when a lens has fewer than ``needed`` usable views: per lens, each image's outcome
    (``detections`` {lens: [(file, Detection)]})."""
    sections = []
    for lens, found in detections.items():
        usable = sum(d.corners is not None for _, d in found)
        outcome = [(f, d.reason or f"board found ({d.method})") for f, d in found]
        sections.append(f"<h2>{lens}: {usable} usable views of {len(found)} (at least {needed} needed)</h2>"
                        + _list(outcome))
    _write_page(out, "<h2>verdict</h2><p>no calibration: too few usable board views</p>" + "".join(sections))


def _write_page(out, body: str) -> None:
    atomic_write_text(out / "report.html", "<!doctype html><html><head><meta charset='utf-8'><title>calibration "
                      "report</title><style>td{padding:0 1em}</style></head><body><h1>calibration report</h1>"
                      + body + "</body></html>\n")
