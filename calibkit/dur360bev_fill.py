"""``calibkit fill-dur360bev``: the calibration Dur360BEV does not ship, in the file ``convertkit dur360bev
--calibration`` reads.

Intrinsics: an OCam model per hemisphere from dual-fisheye board images (``fit-ocam --dual-fisheye``), or, without
boards, the official code's ideal 203° equidistant lens.  Extrinsics: ``T_camera<-lidar`` per hemisphere, started
from the official assumption (lenses co-located with and axis-aligned to the LiDAR) and refined by the targetless
edge alignment on the dataset's own frames; what the data cannot determine is reported and left at the assumption.

Output (JSON): ``{"format": "gahf-dur360bev-calibration", "version": 1, "convention": ..., "cameras": {CHANNEL:
{"half", "camera_model", "intrinsics_source", "camera_from_lidar", "lidar_from_camera", "extrinsics_source",
"rotation_std_deg", "translation_std_m"}}, "notes": [...]}`` with ``CHANNEL`` in CAM_FRONT, CAM_BACK.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import cv2
import numpy as np

import calibkit
from calibkit.cli_support import UserError, atomic_write_text
from calibkit.dur360bev_rig import CHANNEL_OF_HALF, LENS_FOV_DEG, nominal_camera_from_lidar, upright_halves
from calibkit.extrinsics.problem import CONVENTION, CameraInput, ExtrinsicRequest
from calibkit.extrinsics.frames import Frame
from calibkit.extrinsics.rigid import to_record

FORMAT = "gahf-dur360bev-calibration"
OUSTER_FIELDS = 9                      # x y z intensity t reflectivity ring ambient range(mm)
CHANNEL_OF_FIT_LENS = {"front": "CAM_FRONT", "rear": "CAM_BACK"}   # calibkit.fit.dual's lens names
MAX_ROTATION_STD_DEG = 0.5             # refinements less certain than this keep the assumption
MAX_TRANSLATION_STD_M = 0.05


def read_ouster(path: Path) -> np.ndarray:
    """``(N, 4)`` x, y, z, intensity of the returns (range > 0) of a Dur360BEV Ouster ``.bin``."""
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise UserError(f"{path}: unreadable scan ({error.strerror})") from None
    if len(data) % (4 * OUSTER_FIELDS):
        raise UserError(f"{path}: truncated scan ({len(data)} bytes, not a multiple of {4 * OUSTER_FIELDS})")
    records = np.frombuffer(data, dtype="<f4").reshape(-1, OUSTER_FIELDS)
    records = records[records[:, 8] > 0]
    if not np.all(np.isfinite(records)):
        raise UserError(f"{path}: points: NaN or infinite values in returns")
    return records[:, :4].astype(np.float64)


def dataset_frames(root: Path, count: int) -> list[tuple[str, Path, Path]]:
    """``count`` evenly spread (stem, image, scan) triples of ``image/data`` and ``ouster_points/data``."""
    images = {p.stem: p for p in sorted((root / "image" / "data").glob("*.png"))}
    scans = {p.stem: p for p in sorted((root / "ouster_points" / "data").glob("*.bin"))}
    if not images:
        raise UserError(f"{root / 'image' / 'data'}: no dual-fisheye PNG frames (is this a Dur360BEV folder?)")
    missing = sorted(set(images) - set(scans))
    if missing:
        raise UserError(f"{root / 'ouster_points' / 'data' / (missing[0] + '.bin')}: missing scan for image "
                        f"{images[missing[0]].name}")
    stems = sorted(images)
    chosen = sorted(set(np.linspace(0, len(stems) - 1, min(count, len(stems))).astype(int)))
    return [(stems[i], images[stems[i]], scans[stems[i]]) for i in chosen]


def _intrinsics(boards, pattern, square, size: int, work: Path) -> tuple[dict, list[str]]:
    """``{channel: (camera, source)}`` and notes."""
    if not boards:
        ideal = calibkit.OCam.equidistant(size, size, LENS_FOV_DEG)
        source = f"ideal equidistant {LENS_FOV_DEG:g} deg lens (official assumption; no board images given)"
        return {channel: (ideal, source) for channel in CHANNEL_OF_HALF.values()}, [
            "intrinsics not determined: no board images, the ideal 203 deg equidistant lens is assumed"]
    from calibkit.fit.pipeline import run

    if pattern is None or square is None:
        raise UserError("--boards: board images need --pattern COLSxROWS and --square METRES")
    results = run(boards, pattern, square, model="ocam", dual=True, fov_deg=LENS_FOV_DEG, out=work / "intrinsics")
    lenses, notes = {}, []
    for result in results:
        channel = CHANNEL_OF_FIT_LENS[result.name]
        if (result.camera.width, result.camera.height) != (size, size):
            raise UserError(f"--boards: the board images give {result.camera.width}x{result.camera.height} "
                            f"hemispheres, the dataset's are {size}x{size}")
        lenses[channel] = (result.camera, f"fit-ocam on {len(result.files)} dual-fisheye board views, "
                                          f"RMS {result.rms_px:.3f} px")
        if not result.converged:
            notes.append(f"{channel}: the OCam fit did not converge")
    return lenses, notes


def _refine(lenses: dict, frames, work: Path) -> tuple[dict, list[str]]:
    """Targetless refinement of both hemispheres together; ``{channel: ExtrinsicResult | None}``, notes."""
    from calibkit.extrinsics import targetless

    folders = {channel: work / channel for channel in lenses}
    for folder in [*folders.values(), work / "scans"]:
        folder.mkdir(parents=True, exist_ok=True)
    paired = []
    for stem, image_path, scan_path in frames:
        image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if image is None or image.shape[1] != 2 * image.shape[0]:
            raise UserError(f"{image_path}: not a readable dual-fisheye frame (width must be twice the height)")
        halves = upright_halves(image)
        for channel, folder in folders.items():
            cv2.imwrite(str(folder / f"{stem}.png"), halves[channel])
        np.save(work / "scans" / f"{stem}.npy", read_ouster(scan_path))
        paired.append(Frame(stem, work / "scans" / f"{stem}.npy",
                            tuple(folders[channel] / f"{stem}.png" for channel in lenses)))
    cameras = tuple(CameraInput(channel, source, camera, nominal_camera_from_lidar(channel))
                    for channel, (camera, source) in lenses.items())
    try:
        results = targetless.solve(ExtrinsicRequest(cameras, tuple(paired)))
    except UserError as error:
        return {channel: None for channel in lenses}, [f"extrinsics not refined ({error}); the official "
                                                        "co-located assumption is kept"]
    refined, notes = {}, []
    for channel, result in zip(lenses, results):
        certain = (np.max(result.rotation_std_deg) <= MAX_ROTATION_STD_DEG and
                   np.max(result.translation_std_m) <= MAX_TRANSLATION_STD_M and not result.notes)
        refined[channel] = result if certain else None
        notes.extend(f"{channel}: {note}" for note in result.notes)
        if not certain:
            notes.append(f"{channel}: extrinsics not determined by the data (rotation std "
                         f"{np.max(result.rotation_std_deg):.2f} deg, translation std "
                         f"{100 * np.max(result.translation_std_m):.1f} cm); the official assumption is kept")
    return refined, notes


def fill(dataset: Path, out: Path, boards=None, pattern=None, square=None, frames: int = 20) -> dict:
    """Write the calibration file ``out`` for the Dur360BEV folder ``dataset``; returns its document."""
    dataset = Path(dataset)
    chosen = dataset_frames(dataset, frames)
    probe = cv2.imread(str(chosen[0][1]), cv2.IMREAD_UNCHANGED)
    if probe is None or probe.shape[1] != 2 * probe.shape[0]:
        raise UserError(f"{chosen[0][1]}: not a readable dual-fisheye frame (width must be twice the height)")
    with tempfile.TemporaryDirectory(prefix="fill-dur360bev-") as temporary:
        work = Path(temporary)
        lenses, notes = _intrinsics(boards, pattern, square, probe.shape[0], work)
        refined, refine_notes = _refine(lenses, chosen, work)
    notes += refine_notes
    cameras = {}
    for channel, (camera, source) in lenses.items():
        result = refined.get(channel)
        transform = result.camera_from_lidar if result is not None else nominal_camera_from_lidar(channel)
        model = camera.to_dict()
        cameras[channel] = {
            "half": next(h for h, c in CHANNEL_OF_HALF.items() if c == channel),
            "camera_model": {"type": model["model"], **model}, "intrinsics_source": source,
            "camera_from_lidar": to_record(transform), "lidar_from_camera": to_record(np.linalg.inv(transform)),
            "extrinsics_source": (f"targetless edge alignment on {len(chosen)} frames" if result is not None
                                  else "official assumption: co-located with and axis-aligned to the LiDAR"),
            "rotation_std_deg": None if result is None else np.asarray(result.rotation_std_deg).tolist(),
            "translation_std_m": None if result is None else np.asarray(result.translation_std_m).tolist(),
        }
    document = {"format": FORMAT, "version": 1, "convention": CONVENTION, "dataset": str(dataset),
                "cameras": cameras, "notes": notes}
    atomic_write_text(out, json.dumps(document, indent=2) + "\n")
    return document


def add_command(commands) -> None:
    """Register ``fill-dur360bev`` on calibkit's subparsers."""
    from calibkit.cli_support import parse_pattern

    def handler(args) -> None:
        document = fill(Path(args.dataset), Path(args.out), args.boards,
                        parse_pattern(args.pattern) if args.pattern else None, args.square, args.frames)
        for channel, record in document["cameras"].items():
            print(f"{channel}: intrinsics: {record['intrinsics_source']}; extrinsics: {record['extrinsics_source']}")
        for note in document["notes"]:
            print(f"note: {note}")
        print(f"wrote {args.out}")

    sub = commands.add_parser("fill-dur360bev", help="Dur360BEV's missing calibration (OCam + LiDAR extrinsics)",
                              description=__doc__.splitlines()[0].strip("`"))
    sub.set_defaults(handler=handler)
    sub.add_argument("dataset", help="Dur360BEV folder (image/data, ouster_points/data)")
    sub.add_argument("--boards", nargs="+", metavar="BOARD_IMAGES", help="dual-fisheye checkerboard images/folders")
    sub.add_argument("--pattern", help="board inner corners COLSxROWS")
    sub.add_argument("--square", type=float, help="board square size in metres")
    sub.add_argument("--frames", type=int, default=20, help="dataset frames used for the extrinsic refinement")
    sub.add_argument("--out", required=True, help="calibration JSON for convertkit dur360bev --calibration")
