"""``report.html`` of an extrinsic fit: the transform, its uncertainty, per-frame consistency and the overlays."""
from __future__ import annotations

import html
from pathlib import Path

from calibkit.cli_support import atomic_write_text


def _rows(cells) -> str:
    return "".join(f"<tr>{''.join(f'<td>{html.escape(str(c))}</td>' for c in row)}</tr>" for row in cells)


def write_report(path: Path, document: dict, overlays: list[str]) -> None:
    """HTML summary of ``extrinsics.json``'s ``document``; ``overlays`` are PNG names beside the report."""
    sections = [f"<h1>LiDAR-camera extrinsics ({html.escape(document['method'])})</h1>",
                f"<p>{html.escape(document['convention'])}</p>"]
    for camera in document["cameras"]:
        t = camera["camera_from_lidar"]["translation"]
        q = camera["camera_from_lidar"]["rotation_wxyz"]
        sections.append(f"<h2>{html.escape(camera['name'])} ({html.escape(camera['file'])})</h2>")
        sections.append("<table>" + _rows([
            ("translation (m)", ", ".join(f"{v:.4f}" for v in t)),
            ("rotation (w, x, y, z)", ", ".join(f"{v:.6f}" for v in q)),
            ("rotation std (deg, about x, y, z)", ", ".join(f"{v:.4f}" for v in camera["rotation_std_deg"])),
            ("translation std (cm)", ", ".join(f"{100 * v:.3f}" for v in camera["translation_std_m"])),
            (f"residual RMS ({camera['residual_unit']})", f"{camera['residual_rms']:.4g}"),
        ]) + "</table>")
        frames = camera.get("per_frame", [])
        if frames:
            keys = [k for k in frames[0] if k != "frame"]
            sections.append("<h3>Per-frame consistency</h3><table><tr><th>frame</th>"
                            + "".join(f"<th>{html.escape(k)}</th>" for k in keys) + "</tr>"
                            + _rows([[f["frame"]] + [f"{f[k]:.4g}" if isinstance(f[k], float) else f[k]
                                                     for k in keys] for f in frames]) + "</table>")
    for note in document.get("notes", []):
        sections.append(f"<p class='note'>{html.escape(note)}</p>")
    if overlays:
        sections.append("<h2>Overlays (LiDAR points coloured by range)</h2>")
        sections.extend(f"<figure><img src='{html.escape(name)}' width='640'><figcaption>{html.escape(name)}"
                        "</figcaption></figure>" for name in overlays)
    atomic_write_text(path, "<!doctype html><html><head><meta charset='utf-8'><title>extrinsics</title>"
                      "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}td,th{padding:2px 8px;"
                      "border-bottom:1px solid #ddd}</style></head><body>" + "\n".join(sections) + "</body></html>\n")
