"""Summary of a block (what ``aerotri info`` shows): counts, roles, rays, overlaps, the
camera model and the interior orientation of every photo (FORMAT v2)."""

from __future__ import annotations

from collections import Counter

import numpy as np

from aerotri.block import Block, Camera
from aerotri.crs import describe_crs
from aerotri.diagnostics import as_records


def camera_summary(cam: Camera) -> dict:
    """One camera as JSON-ready values; ``model`` (None for v1) holds the interior model."""
    out = {"id": cam.id, "f_mm": cam.f_mm, "x0_mm": cam.x0_mm, "y0_mm": cam.y0_mm,
           "format_mm": list(cam.format_mm) if cam.format_mm else None,
           "sigma_mm": cam.sigma_mm}
    if cam.mounting_kappa_rad:                # only a turned camera: the key as in block.toml
        out["mounting_kappa_deg"] = float(np.degrees(cam.mounting_kappa_rad))
    m = cam.model
    if m is None:
        return out
    d = m.distortion
    dist = None
    if d is not None:
        dist = {"r0_mm": d.r0_mm, **{k: getattr(d, k) for k in ("k0", "k1", "k2", "k3",
                                                                 "p1", "p2")},
                "table_points": len(d.table_radius_mm),
                "table_residual_max_um": (float(np.max(np.abs(d.table_residuals_um)))
                                          if d.table_radius_mm else None)}
    out["model"] = {
        "kind": "film" if m.fiducials_mm else "digital",
        "symmetry_point_mm": list(m.symmetry_point_mm) if m.symmetry_point_mm else None,
        "pixel_size_mm": m.pixel_size_mm,
        "image_size_px": list(m.image_size_px) if m.image_size_px else None,
        "pixel_axes": m.pixel_axes.value, "fiducials": len(m.fiducials_mm),
        "transformation": cam.transformation.value if m.fiducials_mm else None,
        "fit": cam.fit_direction.value if m.fiducials_mm else None,
        "tolerance_um": cam.tolerance_um, "distortion": dist}
    return out


def interior_summary(block: Block) -> list[dict]:
    """Per photo with a fiducial interior orientation: RMS, sigma0, worst fiducial, flagged
    marks, the transformation's parameters (scan frame, :class:`aerotri.camera.
    Transformation` order), residuals per fiducial (um)."""
    out = []
    for photo, io in block.interior.items():
        length = np.hypot(io.residuals_um[:, 0], io.residuals_um[:, 1])
        k = int(np.argmax(length))
        out.append({"photo": photo, "camera": io.camera, "transformation": io.kind.value,
                    "fiducials": len(io.fiducial_ids), "redundancy": io.redundancy,
                    "rms_um": io.rms_um, "sigma0_um": io.sigma0_um,
                    "worst_fiducial": io.fiducial_ids[k], "worst_um": float(length[k]),
                    "tolerance_um": io.tolerance_um, "flagged": list(io.flagged),
                    "params": io.params.tolist(),
                    "residuals_um": {f: r for f, r in zip(io.fiducial_ids,
                                                          io.residuals_um.tolist())}})
    return out


def summarize(block: Block) -> dict:
    """Counts and geometry indicators of a block, as plain JSON-ready values.

    The forward overlap of a model is estimated from the image x-parallax of its common
    points: ``1 - median(x_left - x_right) / width`` (the photo base over the frame width,
    exact for vertical photos over flat ground); width is the camera format or, without
    one, the extent of the measured x on the left photo.
    """
    obs = block.image
    rays = obs.rays_per_point()
    roles = Counter(block.point_role(p) for p in obs.point_ids)
    if block.ground is not None:
        unmeasured = [r for p, r in zip(block.ground.ids, block.ground.roles)
                      if p not in obs._point_pos]
        for r in unmeasured:
            roles[f"{r} (not measured)"] += 1
    strip_points = {}
    strips = []
    for s in block.strips:
        common, overlap, weak = [], [], []
        ctrl = chk = 0
        pts = set()
        for p in s.photos:
            pts.update(obs.point_idx[obs.rows_of_photo(p)].tolist())
        for m in s.models:
            idx, xl, xr = block.pair(m.left, m.right)
            common.append(len(idx))
            if len(idx) < 6:
                weak.append(f"{m.left}-{m.right} ({len(idx)})")
            if len(idx):
                cam = block.camera_of(m.left)
                xs = block.image_xy_reduced(obs.rows_of_photo(m.left))[:, 0]
                width = cam.photo_format_mm[0] if cam.format_mm else float(np.ptp(xs)) or 1.0
                overlap.append(float(1.0 - np.median(xl[:, 0] - xr[:, 0]) / width))
        for i in pts:
            r = block.point_role(obs.point_ids[i])
            ctrl += r in ("control", "horizontal", "vertical")
            chk += r == "check"
        strip_points[s.id] = pts
        strips.append({"id": s.id, "photos": len(s.photos), "models": len(s.models),
                           "common_points": common, "forward_overlap": overlap, "weak_models": weak,
                           "control": ctrl, "check": chk, "points": len(pts)})
    in_strips = Counter(i for pts in strip_points.values() for i in pts)
    extent = None
    if block.ground is not None and len(block.ground):
        xyz = block.ground.XYZ_m
        extent = {c: [float(np.nanmin(xyz[:, k])), float(np.nanmax(xyz[:, k]))]
                  for k, c in enumerate("XYZ") if np.any(np.isfinite(xyz[:, k]))} or None
        if extent is not None and len(extent) < 3:
            extent = None
    crs_info = None
    if block.crs is not None:
        crs_info = describe_crs(block.crs)
    return {
        "name": block.name, "description": block.description, "path": block.path, "crs": block.crs,
        "crs_info": crs_info,
        "format_version": block.format_version,
        "cameras": [camera_summary(c) for c in block.cameras.values()],
        "measured_in": "pixels" if block.measured is not None else "mm",
        "interior": interior_summary(block), "flagged_photos": list(block.flagged_photos),
        "photos": len(set(block.photos)), "models": len(block.models), "points": len(obs.point_ids),
        "observations": len(obs), "roles": dict(sorted(roles.items())),
        "rays_per_point": {str(k): int(v) for k, v in sorted(Counter(rays.tolist()).items())},
        "points_in_several_strips": int(sum(1 for v in in_strips.values() if v > 1)),
        "ground_extent": extent, "strips": strips, "warnings": as_records(block.warnings),
        "navigation": _navigation_summary(block)}


def _navigation_summary(block: Block):
    """GNSS/IMU counts and settings (None without gnss.csv)."""
    nav = block.navigation
    if nav is None:
        return None
    st = nav.settings
    return {"gnss_photos": len(nav.gnss), "timed": nav.gnss.has_time,
            "imu_photos": 0 if nav.imu is None else len(nav.imu),
            "sigma_xy_m": st.sigma_xy_m, "sigma_z_m": st.sigma_z_m,
            "lever_arm_m": list(st.lever_arm_m)}
