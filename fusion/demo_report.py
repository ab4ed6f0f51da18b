"""The demo's summary: the figures a newcomer looks at first, as ``index.html`` beside the artefacts."""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from calibkit.cli_support import atomic_write_text


def lens_fit_quality(folder: Path, truth) -> dict:
    """Per lens of a dual-fisheye fit: principal-point error (px) and the largest ray-direction error (deg) over
    the lens's image circle, against the simulated lens ``truth``."""
    import calibkit

    out = {}
    v, u = np.mgrid[0:truth.height:8, 0:truth.width:8].reshape(2, -1).astype(float)
    rays_true, valid_true = truth.unproject(np.stack([u, v], -1))
    for lens in ("front", "rear"):
        fitted = calibkit.load_camera(folder / f"camera_{lens}.json")
        rays, valid = fitted.unproject(np.stack([u, v], -1))
        both = np.asarray(valid) & np.asarray(valid_true)
        cosine = np.clip(np.sum(np.asarray(rays)[both] * np.asarray(rays_true)[both], axis=1), -1, 1)
        out[lens] = {"principal_point_error_px": float(np.hypot(fitted.xc - truth.xc, fitted.yc - truth.yc)),
                     "max_ray_error_deg": float(np.degrees(np.arccos(cosine)).max())}
    return out


def leaderboard_rows(markdown: Path) -> list[str]:
    """Method names of the leaderboard's first table, best first."""
    rows = []
    for line in markdown.read_text().splitlines():
        if line.startswith("| ") and not line.startswith("| Method"):
            rows.append(line.split("|")[1].strip().strip("*_"))
        elif rows and not line.strip():
            break
    return rows


def camera_contribution(csv: Path, full: str, ablated: str) -> float:
    """NDS of method ``full`` minus that of ``ablated`` (its camera BEV zeroed) in a leaderboard's CSV table."""
    import pandas as pd

    table = pd.read_csv(csv, index_col="Method")
    return float(table.loc[full, "NDS"] - table.loc[ablated, "NDS"])


def checks(summary: dict) -> list[dict]:
    """The demo's results against their targets: ``{"check", "measured", "target", "passed"}`` rows."""
    rows = []

    def add(check: str, value: float, unit: str, limit: float, below: bool = True) -> None:
        passed = value < limit if below else value > limit
        rows.append({"check": check, "measured": f"{value:.3g} {unit}".strip(),
                     "target": f"{'<' if below else '>'} {limit:g} {unit}".strip(), "passed": bool(passed)})

    for lens, figures in summary["lens fit vs truth"].items():
        add(f"dual-fisheye fit, {lens} lens: principal point", figures["principal_point_error_px"], "px", 0.5)
        add(f"dual-fisheye fit, {lens} lens: largest ray error", figures["max_ray_error_deg"], "deg", 0.02)
    board = summary["board extrinsics vs truth"]
    add("LiDAR-camera extrinsics (board): rotation", board["rotation_error_deg"], "deg", 0.5)
    add("LiDAR-camera extrinsics (board): translation", board["translation_error_cm"], "cm", 1.0)
    for channel, errors in summary["Dur360BEV fill-in extrinsics vs truth"].items():
        add(f"Dur360BEV fill-in, {channel}: rotation", errors["rotation_error_deg"], "deg", 0.6)
        add(f"Dur360BEV fill-in, {channel}: translation", errors["translation_error_cm"], "cm", 3.0)
    ranking = summary["leaderboard (best first)"]
    weak, full = summary["weak submission"], summary["full model"]
    rows.append({"check": "leaderboard ranks the weak submission below the model it was made from",
                 "measured": f"{full} #{ranking.index(full) + 1}, {weak} #{ranking.index(weak) + 1}",
                 "target": "below", "passed": ranking.index(weak) > ranking.index(full)})
    add("GA-HF camera contribution (NDS, full minus camera BEV zeroed)",
        summary["GA-HF camera contribution (NDS, full minus camera BEV zeroed)"], "", 0.0, below=False)
    return rows


def write_index(out: Path, summary: dict, figures: list[tuple[str, str]], reports: list[tuple[str, str]]) -> Path:
    """``out/index.html``: the checks against their targets, links to every report and plot, the figures (paths
    relative to ``out``), and ``summary.json`` with the checks added."""
    rows = checks(summary)
    summary = {**summary, "checks": rows}
    table = "".join(f"<tr><td>{html.escape(r['check'])}</td><td>{html.escape(r['measured'])}</td>"
                    f"<td>{html.escape(r['target'])}</td><td class='{'pass' if r['passed'] else 'fail'}'>"
                    f"{'pass' if r['passed'] else 'FAIL'}</td></tr>" for r in rows)
    plots = sorted(p.relative_to(out).as_posix() for p in (out / "leaderboard").glob("*.png")) \
        if (out / "leaderboard").is_dir() else []
    links = "".join(f"<li><a href='{html.escape(p)}'>{html.escape(t)}</a></li>"
                    for t, p in [*reports, *((Path(p).stem.replace("_", " "), p) for p in plots)])
    images = "".join(f"<figure><img src='{html.escape(p)}' width='720' alt='{html.escape(t)}'>"
                     f"<figcaption>{html.escape(t)}</figcaption></figure>" for t, p in figures)
    passed = sum(r["passed"] for r in rows)
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>GA-HF toolkit demo</title><style>"
            "body{font-family:sans-serif;max-width:1000px;margin:auto}td,th{padding:3px 8px;border-bottom:1px solid "
            "#ddd;text-align:left}.pass{color:#17702f;font-weight:bold}.fail{color:#b00020;font-weight:bold}"
            "</style></head><body><h1>GA-HF toolkit demo</h1>"
            f"<p>{passed} of {len(rows)} checks pass. Every figure is measured against the simulators' ground truth; "
            f"the run took {summary['seconds']:.0f} s. The training is a few minutes on a CPU: the leaderboard shows "
            "the pipeline working, not the paper's numbers.</p>"
            "<table><tr><th>check</th><th>measured</th><th>target</th><th></th></tr>" + table + "</table>"
            "<h2>Reports and plots</h2><ul>" + links + "<li><a href='summary.json'>summary.json</a> (every figure)"
            "</li></ul><h2>Figures</h2>" + images + "</body></html>\n")
    path = out / "index.html"
    atomic_write_text(path, page)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return path


def transform_errors(fitted: np.ndarray, truth: np.ndarray) -> dict:
    """Rotation (deg) and translation (cm) between two 4x4 transforms."""
    from calibkit.extrinsics.rigid import rotation_angle_deg

    return {"rotation_error_deg": rotation_angle_deg(fitted, truth),
            "translation_error_cm": float(100 * np.linalg.norm(fitted[:3, 3] - truth[:3, 3]))}


def board_extrinsics_quality(extrinsics: Path, truth: Path) -> dict:
    """``fit-extrinsics --method board`` against the scene's ``synthetic_ground_truth.json``."""
    fitted = json.loads(extrinsics.read_text())["cameras"][0]["camera_from_lidar"]["matrix"]
    expected = json.loads(truth.read_text())["camera_from_lidar"]  # the (first) camera's 4x4
    return transform_errors(np.array(fitted), np.array(expected))


def dur360bev_fill_quality(calibration: Path, truth: Path) -> dict:
    """``fill-dur360bev``'s LiDAR extrinsics per hemisphere against the replica's ground truth."""
    document = json.loads(calibration.read_text())
    lidar_from_lens = json.loads(truth.read_text())["calibration"]["lidar_from_lens"]
    return {channel: transform_errors(np.array(document["cameras"][channel]["camera_from_lidar"]["matrix"]),
                                      np.linalg.inv(np.array(lidar_from_lens[lens])))
            for lens, channel in (("front", "CAM_FRONT"), ("rear", "CAM_BACK"))}
