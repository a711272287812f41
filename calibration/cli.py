"""`calibrate`: camera intrinsics, room pose and noise model into the scene file.

    calibrate intrinsics --scene SCENE --camera ID (--images DIR | --video FILE) --board SPEC
    calibrate pose SESSION --scene SCENE [--refine position,focal]
    calibrate noise SESSION --scene SCENE [--pooled] [--plot PNG]
    calibrate import FILE --scene SCENE --floor SPEC [--world-units m] [--map NAME=ID,...]
    calibrate export --scene SCENE -o calibration.toml

Every command but export updates the scene's camera entries in place (atomically, keeping the
user's comments and other keys) unless --dry-run, prints a summary table (or --json), and on bad
input prints one line and exits with 2, leaving the scene file untouched. See docs/calibration.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from camnet.errors import UserError, run_cli
from camnet.scene import Camera, Intrinsics, Scene, SceneError, intrinsics_to_table, load_scene, update_cameras

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
DEFAULT_MAX_VIDEO_VIEWS = 60


# ---------------------------------------------------------------------------- helpers


def _print_table(headers: list[str], rows: list[list[Any]], out=sys.stdout) -> None:
    cells = [[_cell(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    print("  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip(), file=out)
    print("  ".join("-" * w for w in widths), file=out)
    for r in cells:
        print("  ".join(c.rjust(w) if _numeric(c) else c.ljust(w) for c, w in zip(r, widths)).rstrip(), file=out)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _numeric(c: str) -> bool:
    try:
        float(c.split()[0].replace("±", ""))
        return True
    except (ValueError, IndexError):
        return False


def _emit_json(obj: dict) -> None:
    print(json.dumps(obj, indent=2, default=_json_default))


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def _camera(scene: Scene, cid: str) -> Camera:
    for c in scene.cameras:
        if c.id == cid:
            return c
    raise UserError(f"no camera {cid!r} in the scene (has {', '.join(scene.camera_ids)})", source=scene.source,
                    field="cameras")


def _intrinsics_for(cam: Camera, size: tuple[int, int] | None, where: str) -> Intrinsics:
    """The camera's intrinsics checked against the image size, or ideal ones from its FOV."""
    if cam.intrinsics is not None:
        i = cam.intrinsics
        if size is not None and (i.width, i.height) != tuple(size):
            raise UserError(f"camera {cam.id!r}: the images are {size[0]}x{size[1]} but the scene's intrinsics are "
                            f"for {i.width}x{i.height} (calibrate intrinsics at this resolution)", source=where)
        return i
    if size is None:
        raise UserError(f"camera {cam.id!r} has no intrinsics and the image size is unknown", source=where)
    return Intrinsics.from_fov(int(size[0]), int(size[1]), cam.fov)


def _write(scene_path: Path, updates: dict, dry_run: bool, hint: str = "") -> bool:
    if dry_run or not updates:
        return False
    try:
        update_cameras(scene_path, updates)
    except SceneError as exc:
        if hint:
            raise UserError(f"{exc.reason} ({hint})", source=exc.source, field=exc.field) from None
        raise
    return True


def _nearest_on_boundary(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-300), 0, 1)
    q = a + t[:, None] * ab
    return q[np.argmin(np.linalg.norm(q - p, axis=1))]


def _writing(path, write) -> None:
    """Run a file write; an OS error (no such folder, no permission, disk full) is the user's."""
    try:
        write()
    except OSError as exc:
        raise UserError(f"cannot write ({exc.strerror or exc})", source=str(path)) from None


def _ids(value: str | None) -> list[str] | None:
    if not value:
        return None
    return [v.strip() for v in value.split(",") if v.strip()]


def _load_session(path: str):
    from recordings.session import load_session

    return load_session(path)


# ---------------------------------------------------------------------------- intrinsics


def _image_views(args, detector, board):
    from tqdm import tqdm
    import cv2

    from calibration.intrinsics import judge_views

    views, size = [], None
    if args.images:
        folder = Path(args.images)
        if not folder.is_dir():
            raise UserError("no such folder", source=str(folder))
        files = sorted(p for p in folder.glob(args.glob) if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise UserError(f"no images ({', '.join('*' + s for s in IMAGE_SUFFIXES[:3])}, ...) in the folder; "
                            f"calibration needs at least 4 views", source=str(folder))
        for f in tqdm(files, desc="detect", unit="img", file=sys.stderr, disable=None, leave=False):
            img = cv2.imread(str(f), cv2.IMREAD_COLOR)
            if img is None:
                raise UserError("not a readable image", source=str(f))
            s = (img.shape[1], img.shape[0])
            if size is None:
                size = s
            elif s != size:
                raise UserError(f"is {s[0]}x{s[1]}, the other images {size[0]}x{size[1]} (one camera, one size)",
                                source=str(f))
            views.append(detector.detect(img, f.name))
        return judge_views(views, board, size, 0.0), size
    cap = cv2.VideoCapture(str(args.video))
    if not Path(args.video).is_file() or not cap.isOpened():
        raise UserError("no such video or OpenCV cannot open it", source=str(args.video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 0
    if args.every < 0:
        raise UserError(f"must be >= 1, got {args.every}", source="--every")
    every = args.every or (max(1, math.ceil(n / DEFAULT_MAX_VIDEO_VIEWS)) if n else 1)
    i = 0
    with tqdm(total=n or None, desc="detect", unit="frame", file=sys.stderr, disable=None, leave=False) as bar:
        while True:
            ok = cap.grab()
            if not ok:
                break
            if i % every == 0:
                ok, img = cap.retrieve()
                if ok:
                    size = size or (img.shape[1], img.shape[0])
                    views.append(detector.detect(img, f"frame {i}"))
            i += 1
            bar.update(1)
    cap.release()
    if not views:
        raise UserError("holds no readable frames; calibration needs at least 4 views", source=str(args.video))
    return judge_views(views, board, size, args.min_motion), size


def cmd_intrinsics(args) -> int:
    from calibration.intrinsics import BoardDetector, calibrate, calibration_flags, parse_board
    from calibration.pose import horizontal_fov

    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    cam = _camera(scene, args.camera)
    board = parse_board(args.board)
    views, size = _image_views(args, BoardDetector(board), board)
    flags = calibration_flags(args.fix_aspect, args.zero_tangent, args.fix_k3, args.rational)
    where = str(args.images or args.video)
    fit = calibrate(views, size, flags, cam.id, where, drop_outliers=not args.keep_outliers)
    fov = horizontal_fov(fit.intrinsics, cam.tilt)
    update = {"intrinsics": intrinsics_to_table(fit.intrinsics), "fov_deg": round(math.degrees(fov), 6)}
    written = _write(scene_path, {cam.id: update}, args.dry_run)
    i = fit.intrinsics
    if args.json:
        _emit_json({"command": "intrinsics", "scene": str(scene_path), "camera": cam.id, "written": written,
                    "board": board.describe(), "rms_px": fit.rms, "intrinsics": intrinsics_to_table(i),
                    "std_px": fit.std, "fov_deg": math.degrees(fov),
                    "views": [{"name": v.name, "used": v.found and not v.reason, "reason": v.reason,
                               "error_px": fit.view_errors.get(v.name)} for v in fit.views]})
        return 0
    print(f"camera {cam.id}: {board.describe()}, {len(fit.used)} of {len(fit.views)} views used")
    _print_table(["view", "status", "error px"],
                 [[v.name, "used" if v.found and not v.reason else v.reason, fit.view_errors.get(v.name, float("nan"))]
                  for v in fit.views])
    print()
    _print_table(["camera", "size", "fx", "fy", "cx", "cy", "k1", "k2", "fov deg", "rms px"],
                 [[cam.id, f"{i.width}x{i.height}", f"{i.fx:.2f} ±{fit.std.get('fx', 0):.2f}",
                   f"{i.fy:.2f} ±{fit.std.get('fy', 0):.2f}", f"{i.cx:.2f}", f"{i.cy:.2f}", i.distortion[0],
                   i.distortion[1] if len(i.distortion) > 1 else 0.0, math.degrees(fov), fit.rms]])
    print(f"{'wrote' if written else 'dry run, not written:'} {scene_path}")
    return 0


# ---------------------------------------------------------------------------- pose


def _session_inputs(args, need: str):
    from calibration.sessions import (check_session_against_scene, image_size, measure_session, read_placements_csv,
                                      scanline_configs)

    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    session = _load_session(args.session)
    timed = read_placements_csv(args.placements) if args.placements else None
    ids = check_session_against_scene(session, scene, _ids(args.cameras), str(scene_path), need, timed)
    intr = {cid: _intrinsics_for(_camera(scene, cid), image_size(session, cid), str(session.path)) for cid in ids}
    configs = scanline_configs(args.node_config)
    meas = measure_session(session, scene, ids, configs, progress=not args.json, timed=timed)
    return scene_path, scene, session, ids, intr, meas


def _seen(m, session, needs: str):
    """The frames where the camera saw the target; none at all is the user's error."""
    vis = m.visible()
    if vis.n_seen == 0:
        raise UserError(f"camera {m.camera_id!r} never saw the target in {len(m.frames)} frames with a known position; "
                        f"{needs} distinct floor points", source=str(session.path))
    return vis


def _marker_height(args, session) -> float | None:
    if args.marker_height is not None:
        if not args.marker_height > 0:
            raise UserError(f"must be > 0, got {args.marker_height}", source="--marker-height")
        return args.marker_height
    return session.ground_truth.marker_height if session.ground_truth is not None else None


def cmd_pose(args) -> int:
    from calibration.pose import (REFINABLE, fit_pose, horizontal_fov, min_points, missed_points, predicted_bearings,
                                  scale_focal)
    from clusterhead.core.geometry import scene_segments

    refine = tuple(_ids(args.refine) or ())
    bad = [r for r in refine if r not in REFINABLE]
    if bad:
        raise UserError(f"cannot refine {', '.join(bad)} (choose from {', '.join(REFINABLE)})", source="--refine")
    scene_path, scene, session, ids, intr, meas = _session_inputs(args, "pose")
    marker_h = _marker_height(args, session)
    blockers = scene_segments(scene)
    fits, updates, rows, report, predicted = [], {}, [], [], {}
    for cid in ids:
        cam, k, m = _camera(scene, cid), intr[cid], meas[cid]
        vis = _seen(m, session, f"pose needs at least {min_points(refine)}")
        fit = fit_pose(cid, vis.points, vis.columns, k, cam.position, cam.theta, cam.tilt, refine, args.loss,
                       cam.height, marker_h, source=str(session.path), groups=vis.groups)
        fits.append(fit)
        predicted[cid] = predicted_bearings(vis.points, fit.position, fit.theta)
        k_new = scale_focal(k, fit.focal_scale)
        missed = missed_points(m.points, m.seen, fit.position, fit.theta, k_new, cam.tilt, blockers)
        upd: dict[str, Any] = {"theta_deg": round(math.degrees(fit.theta), 6)}
        clamped, pos = None, fit.position
        if "position" in refine:
            if not scene.room.contains(pos[None, :])[0]:
                # a camera on a wall comes out a little outside about half the time: put it on the wall
                clamped, pos = pos, _nearest_on_boundary(pos, scene.room.boundary)
            upd["position"] = [round(float(x), 6) for x in pos]
        if "focal" in refine:
            upd["intrinsics"] = intrinsics_to_table(k_new)
            upd["fov_deg"] = round(math.degrees(horizontal_fov(k_new, cam.tilt)), 6)
        updates[cid] = upd
        missed_placements = sorted({int(g) for g in m.groups[missed]})
        report.append({"camera": cid, "theta_deg": math.degrees(fit.theta), "theta_std_deg": math.degrees(fit.theta_std),
                       "theta_before_deg": math.degrees(cam.theta), "position": pos,
                       "position_std": fit.position_std, "focal_scale": fit.focal_scale,
                       "position_clamped_from": clamped,
                       "points": fit.n_points, "measurements": fit.n_measurements, "rms_deg": fit.rms_deg,
                       "rms_lateral": fit.rms_lateral, "outliers": int(fit.outliers.sum()), "edge": int(fit.edge.sum()),
                       "outlier_frames": vis.frames[fit.outliers], "missed": len(missed),
                       "missed_frames": m.frames[missed], "missed_groups": missed_placements})
        rows.append([cid, f"{math.degrees(cam.theta):.3f}", f"{math.degrees(fit.theta):.3f} ±{math.degrees(fit.theta_std):.3f}",
                     f"{pos[0]:.2f}, {pos[1]:.2f}" if "position" in refine else "-",
                     f"{k_new.fx:.1f}" if "focal" in refine else "-", fit.n_points, fit.n_measurements,
                     fit.rms_deg, fit.rms_lateral, int(fit.outliers.sum()), int(fit.edge.sum()), len(missed)])
    if args.plot:  # before the scene: a plot that cannot be written leaves the scene untouched
        from calibration.plots import plot_pose

        _writing(args.plot, lambda: plot_pose(fits, predicted, args.plot))
    written = _write(scene_path, updates, args.dry_run)
    if args.json:
        _emit_json({"command": "pose", "scene": str(scene_path), "session": str(session.path), "written": written,
                    "refine": list(refine), "loss": args.loss, "units": scene.units, "cameras": report})
        return 0
    _print_table(["camera", "θ before", "θ after (deg)", "position", "fx", "points", "meas", "rms deg",
                  f"rms {scene.units}", "outliers", "edge", "missed"], rows)
    for rep in report:
        if rep["position_clamped_from"] is not None:
            x, y = rep["position_clamped_from"]
            print(f"  {rep['camera']}: fitted position ({x:.2f}, {y:.2f}) is outside the room; put on the wall")
        if rep["missed"]:
            g = rep["missed_groups"]
            print(f"  {rep['camera']}: should have seen the target but did not in {rep['missed']} frames "
                  f"(placements {', '.join(map(str, g[:10]))}{', ...' if len(g) > 10 else ''})")
    print(f"{'wrote' if written else 'dry run, not written:'} {scene_path}")
    return 0


# ---------------------------------------------------------------------------- noise


def cmd_noise(args) -> int:
    from calibration.noise import MIN_NOISE_POINTS, camera_residuals, fit_noise

    if args.bootstrap < 0:
        raise UserError(f"must be >= 0, got {args.bootstrap}", source="--bootstrap")
    scene_path, scene, session, ids, intr, meas = _session_inputs(args, "noise")
    marker_h = _marker_height(args, session)
    fits, data, groups_all, r_all, d_all, edge = [], {}, [], [], [], {}
    for cid in ids:
        cam, k, m = _camera(scene, cid), intr[cid], meas[cid]
        vis = _seen(m, session, f"the noise fit needs at least {MIN_NOISE_POINTS}")
        cr = camera_residuals(cid, vis.points, vis.columns, vis.groups, cam, k, marker_h)
        fits.append(fit_noise(cid, cr.residuals, cr.distances, cr.groups, bootstrap=args.bootstrap, seed=args.seed,
                              source=str(session.path), clip=args.clip))
        edge[cid] = cr.n_edge
        data[cid] = (cr.residuals, cr.distances)
        r_all.append(cr.residuals)
        d_all.append(cr.distances)
        groups_all.append(np.array([f"{cid}/{g}" for g in cr.groups]))
    pooled = fit_noise("pooled", np.concatenate(r_all), np.concatenate(d_all), np.concatenate(groups_all),
                       bootstrap=args.bootstrap, seed=args.seed, source=str(session.path), clip=args.clip)
    if args.pooled:
        updates = {cid: {"sigma_o": _round(pooled.sigma_o), "zeta": _round(pooled.zeta)} for cid in ids}
    else:
        updates = {f.label: {"sigma_o": _round(f.sigma_o), "zeta": _round(f.zeta)} for f in fits}
    zero = [cid for cid, u in updates.items() if u["sigma_o"] == 0 and u["zeta"] == 0]
    if zero:
        raise UserError(f"camera(s) {', '.join(zero)}: every residual is 0, nothing to fit (need measurements with "
                        "noise)", source=str(session.path))
    if args.plot:
        from calibration.plots import plot_noise

        _writing(args.plot, lambda: plot_noise(fits + [pooled], data, args.plot, scene.units, args.clip))
    written = _write(scene_path, updates, args.dry_run)
    if args.json:
        _emit_json({"command": "noise", "scene": str(scene_path), "session": str(session.path), "written": written,
                    "units": scene.units, "wrote_pooled": bool(args.pooled), "bootstrap": args.bootstrap,
                    "seed": args.seed, "cameras": [dict(f.as_dict(), edge=edge[f.label]) for f in fits],
                    "pooled": pooled.as_dict()})
        return 0
    u = scene.units
    _print_table(["camera", f"σo ({u})", "95% CI", "ζ", "95% CI", "points", "meas", "clipped", "edge",
                  f"d range ({u})", f"bias ({u})"],
                 [[f.label, f.sigma_o, f"{f.sigma_o_ci[0]:.3g} – {f.sigma_o_ci[1]:.3g}", f.zeta,
                   f"{f.zeta_ci[0]:.3g} – {f.zeta_ci[1]:.3g}", f.n_points, f.n_measurements, f.n_clipped,
                   edge.get(f.label, sum(edge.values())), f"{f.d_range[0]:.0f} – {f.d_range[1]:.0f}", f.bias] for f in fits + [pooled]])
    wide = [f.label for f in fits if f.sigma_o_ci[0] == 0.0 or f.zeta_ci[0] == 0.0]
    if wide and not args.pooled:
        print(f"note: {len(wide)} of {len(fits)} cameras have too few points to tell sigma_o from zeta (an interval "
              f"reaches 0): more placements near and far, or --pooled ({pooled.n_points} points)")
    print(f"{'wrote' if written else 'dry run, not written:'} {scene_path}"
          + (" (pooled values for every camera)" if args.pooled and written else ""))
    return 0


def _round(x: float) -> float:
    return float(f"{x:.6g}")


# ---------------------------------------------------------------------------- import / export


def _parse_map(value: str | None) -> dict[str, str]:
    out = {}
    for item in _ids(value) or []:
        if "=" not in item:
            raise UserError(f"{item!r} is not NAME=ID", source="--map")
        a, b = item.split("=", 1)
        out[a.strip()] = b.strip()
    return out


def _units_scale(world_units: str, scene_units: str) -> float:
    from calibration.interop import LENGTH_IN_M

    if world_units not in LENGTH_IN_M:
        raise UserError(f"unknown unit {world_units!r} (one of {', '.join(LENGTH_IN_M)})", source="--world-units")
    return LENGTH_IN_M[world_units] / LENGTH_IN_M[scene_units]


def cmd_import(args) -> int:
    from calibration.interop import floor_from_spec, floor_pose, parse_calibration
    from calibration.pose import horizontal_fov

    scene_path = Path(args.scene)
    scene = load_scene(scene_path)
    src = Path(args.file)
    try:
        text = src.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError("no such file", source=str(src)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read ({exc})", source=str(src)) from None
    fmt, cams = parse_calibration(text, str(src))
    mapping = _parse_map(args.map)
    unknown_map = [n for n in mapping if n not in {c.name for c in cams}]
    if unknown_map:
        raise UserError(f"{', '.join(unknown_map)} not in {src} (it has {', '.join(c.name for c in cams)})",
                        source="--map")
    chosen = [(c, mapping.get(c.name, c.name)) for c in cams if not mapping or c.name in mapping]
    missing = [(c.name, sid) for c, sid in chosen if sid not in scene.camera_ids]
    if missing:
        raise UserError(f"{len(missing)} of {len(chosen)} cameras of {src} ({', '.join(n for n, _ in missing)}) are "
                        f"not in the scene (it has {', '.join(scene.camera_ids)}); pass --map NAME=ID,...",
                        source=str(scene_path))
    scale = _units_scale(args.world_units, scene.units)
    floor = floor_from_spec(args.floor, cams, args.floor_x, args.floor_origin, scale)
    updates, rows, report = {}, [], []
    for c, sid in chosen:
        p = floor_pose(c, floor)
        if p.height <= 0:
            raise UserError(f"camera {c.name} is {p.height:.3g} {scene.units} from the floor (not above it): "
                            "check --floor", source=str(src))
        if abs(p.tilt) > math.radians(80):
            raise UserError(f"camera {c.name} looks {math.degrees(p.tilt):.0f}° down: not a roughly horizontal camera "
                            "(camnet's model); check --floor", source=str(src))
        fov = horizontal_fov(p.intrinsics, p.tilt)
        updates[sid] = {"position": [round(float(x), 6) for x in p.position], "theta_deg": round(math.degrees(p.theta), 6),
                        "height": round(p.height, 6), "tilt_deg": round(math.degrees(p.tilt), 6),
                        "fov_deg": round(math.degrees(fov), 6), "intrinsics": intrinsics_to_table(p.intrinsics)}
        report.append({"name": c.name, "camera": sid, "center_world": c.center, "position": p.position,
                       "theta_deg": math.degrees(p.theta), "height": p.height, "tilt_deg": math.degrees(p.tilt),
                       "roll_deg": math.degrees(p.roll), "fov_deg": math.degrees(fov),
                       "intrinsics": intrinsics_to_table(p.intrinsics)})
        rows.append([c.name, sid, f"{p.position[0]:.2f}, {p.position[1]:.2f}", math.degrees(p.theta), p.height,
                     math.degrees(p.tilt), math.degrees(p.roll), math.degrees(fov), p.intrinsics.fx])
    written = _write(scene_path, updates, args.dry_run,
                     hint=f"check --floor, --floor-origin and --world-units (world {args.world_units}, "
                          f"scene {scene.units})")
    if args.json:
        _emit_json({"command": "import", "format": fmt, "file": str(src), "scene": str(scene_path), "written": written,
                    "floor": {"origin": floor.origin, "normal": floor.normal, "x": floor.e1, "scale": floor.scale},
                    "cameras": report})
        return 0
    print(f"{src} ({fmt}): {len(chosen)} cameras")
    _print_table(["name", "camera", f"position ({scene.units})", "θ deg", "height", "tilt deg", "roll deg",
                  "fov deg", "fx"], rows)
    big_roll = [r["name"] for r in report if abs(r["roll_deg"]) > 5]
    if big_roll:
        print(f"note: {', '.join(big_roll)} roll more than 5° about the optical axis; camnet assumes a level image")
    print(f"{'wrote' if written else 'dry run, not written:'} {scene_path}")
    return 0


def cmd_export(args) -> int:
    from calibration.interop import aniposelib_toml
    from camnet.files import atomic_write_text

    scene = load_scene(args.scene)
    ids = _ids(args.cameras)
    cams = tuple(_camera(scene, c) for c in ids) if ids else scene.cameras
    scale = 1.0 / _units_scale(args.world_units or scene.units, scene.units)
    text = aniposelib_toml(cams, scale)
    _writing(args.output, lambda: atomic_write_text(args.output, text))
    if args.json:
        _emit_json({"command": "export", "scene": str(args.scene), "output": str(args.output),
                    "world_units": args.world_units or scene.units, "cameras": [c.id for c in cams]})
        return 0
    _print_table(["camera", "cam", "size", "fx", "height"],
                 [[c.id, f"cam_{i}", f"{c.intrinsics.width}x{c.intrinsics.height}", c.intrinsics.fx, c.height]
                  for i, c in enumerate(cams)])
    print(f"wrote {args.output} (aniposelib layout, world = floor frame, Z up, {args.world_units or scene.units})")
    return 0


# ---------------------------------------------------------------------------- argparse


def build_parser() -> argparse.ArgumentParser:
    from calibration.interop import FLOOR_HELP, LENGTH_IN_M
    from calibration.noise import DEFAULT_BOOTSTRAP, DEFAULT_CLIP
    from calibration.pose import LOSSES

    p = argparse.ArgumentParser(prog="calibrate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Procedure and expected accuracy: docs/calibration.md")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(sp, scene_required=True):
        sp.add_argument("--scene", required=scene_required, help="scene file (TOML) to update in place")
        sp.add_argument("--json", action="store_true", help="print the result as JSON")
        sp.add_argument("--dry-run", action="store_true", help="compute and print, do not write the scene")

    s = sub.add_parser("intrinsics", help="fx, fy, cx, cy, distortion from views of a board")
    common(s)
    s.add_argument("--camera", required=True, help="camera id in the scene")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="folder of images of the board")
    src.add_argument("--video", help="video of the board being moved")
    s.add_argument("--board", required=True, help="chessboard:COLSxROWS:SQUARE (inner corners) | "
                                                  "charuco:COLSxROWS:SQUARE:MARKER:DICT[:inverted][:legacy] (squares)")
    s.add_argument("--glob", default="*", help="images: only files matching this pattern (default *)")
    s.add_argument("--every", type=int, default=0, help="video: use every N-th frame (default: about 60 frames)")
    s.add_argument("--min-motion", type=float, default=0.02,
                   help="video: a view is a duplicate if the board moved less than this fraction of the image "
                        "diagonal (default 0.02)")
    s.add_argument("--fix-aspect", action="store_true", help="fx = fy (CALIB_FIX_ASPECT_RATIO)")
    s.add_argument("--zero-tangent", action="store_true", help="p1 = p2 = 0")
    s.add_argument("--fix-k3", action="store_true", help="k3 = 0")
    s.add_argument("--rational", action="store_true", help="8-coefficient rational model (wide-angle lenses)")
    s.add_argument("--keep-outliers", action="store_true", help="keep views with a large reprojection error")
    s.set_defaults(func=cmd_intrinsics)

    for name, fn, helptext in (("pose", cmd_pose, "theta (and position, focal length) from a calibration session"),
                               ("noise", cmd_noise, "sigma_o and zeta of sigma_v^2 = sigma_o^2 + zeta d^2")):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("session", help="recorded calibration session (folder)")
        common(s)
        s.add_argument("--cameras", help="only these camera ids (comma separated)")
        s.add_argument("--plot", help="write a PNG of the residuals")
        s.add_argument("--placements", metavar="CSV",
                       help="x,y,t_start,t_end per line: where the target stood and when (session seconds), for a "
                            "live recording without [ground_truth]")
        s.add_argument("--marker-height", type=float, default=None,
                       help="the marker's centre above the floor (scene units; default: the session's)")
        s.add_argument("--node-config", action="append", metavar="node.toml",
                       help="the lab nodes' config files: their scan-line settings per camera (repeatable; "
                            "default: the scan-line defaults)")
        if name == "pose":
            s.add_argument("--refine", default="", help="also refine: position, focal (comma separated)")
            s.add_argument("--loss", default="soft_l1", choices=LOSSES, help="robust loss (default soft_l1)")
        else:
            s.add_argument("--pooled", action="store_true", help="write the pooled fit to every camera")
            s.add_argument("--bootstrap", type=int, default=DEFAULT_BOOTSTRAP,
                           help=f"bootstrap resamples for the 95%% intervals (default {DEFAULT_BOOTSTRAP})")
            s.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
            s.add_argument("--clip", type=float, default=DEFAULT_CLIP,
                           help=f"drop residuals beyond this many sigma_v (default {DEFAULT_CLIP:g}; 0 = keep all)")
        s.set_defaults(func=fn)

    s = sub.add_parser("import", help="intrinsics and floor pose from caliscope or aniposelib")
    s.add_argument("file", help="caliscope camera_array.toml or aniposelib calibration.toml")
    common(s)
    s.add_argument("--floor", default="xy", help=f"the floor in the file's world frame: {FLOOR_HELP} (default xy)")
    s.add_argument("--floor-x", help="world direction X,Y,Z of the floor's x axis (default: world x on the floor)")
    s.add_argument("--floor-origin", help="world point X,Y,Z that is the scene's (0, 0) (default: the floor point)")
    s.add_argument("--world-units", default="m", choices=tuple(LENGTH_IN_M), help="the file's length unit (default m)")
    s.add_argument("--map", help="NAME=ID,... file camera names to scene ids (default: same names)")
    s.set_defaults(func=cmd_import)

    s = sub.add_parser("export", help="write the scene's cameras as an aniposelib calibration.toml")
    s.add_argument("--scene", required=True, help="scene file (TOML) to read")
    s.add_argument("-o", "--output", required=True, help="calibration.toml to write")
    s.add_argument("--cameras", help="only these camera ids (comma separated)")
    s.add_argument("--world-units", choices=tuple(LENGTH_IN_M), help="length unit of the file (default: the scene's)")
    s.add_argument("--json", action="store_true", help="print the result as JSON")
    s.set_defaults(func=cmd_export)
    return p


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
