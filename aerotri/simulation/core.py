"""One simulated block: :func:`simulate` (pure, seeded) and the text of its truth/README."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from aerotri.block import (
    Block,
    Blunder,
    Camera,
    ControlBlunder,
    Exterior,
    GroundPoints,
    ImageObservations,
    MeasuredImage,
    Strip,
    Truth,
)
from aerotri.camera import CameraModel, block_photo_coordinates
from aerotri.crs import LocalFrame
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix, wrap_angle
from aerotri.navigation import NavigationTruth
from aerotri.simulation.config import (
    CAMERA_FIELDS,
    CAMERA_SIGMA_FLOOR_MM,
    FAULT_FIELDS,
    SimulationConfig,
    SimulationError,
)
from aerotri.simulation.geometry import (
    _candidate_pairs,
    _earth,
    _gap_nodes,
    _grid,
    _move_lost_control,
    _roles,
    _scan,
    _systematic,
    _terrain,
    cross_strip_plan,
    fiducial_marks,
    lens_displacement,
    photo_id,
    point_id,
)
from aerotri.simulation.gnss import GNSS_FIELDS, simulate_navigation

_STREAMS = ("terrain", "exterior", "points", "check", "film", "noise", "blunders", "control",
            "gaps", "control_blunders", "scan", "gnss", "imu", "cross")
"""The independent random streams, spawned in this order from ``SeedSequence(seed)``:
append new ones at the end, so that existing blocks keep their bytes."""


@dataclass(frozen=True)
class Simulation:
    """What :func:`simulate` returns.

    Attributes
    ----------
    config : SimulationConfig
    block : Block
        The simulated measurements (noise, systematic errors, blunders included); with a
        CRS its ground points and exterior are in the CRS (``block.crs``).
    truth : Truth
        In the block's ground frame (with a CRS: CRS coordinates, angles relative to the
        CRS's axes at each photo, what ``truth/`` holds).
    xy_exact_mm : ndarray, shape (n_obs, 2)
        Error-free collinearity projection of every observation row of ``block.image``.
    xy_systematic_mm : ndarray, shape (n_obs, 2)
        ``xy_exact_mm`` with the systematic errors only (before noise and blunders).
    frame : aerotri.crs.LocalFrame or None
        With a CRS: the local ENU frame the block was simulated in (origin
        ``config.origin_lonlat_h``).
    truth_local : Truth or None
        With a CRS: the truth in ``frame`` (metres, angles in the local axes); the images
        are the collinearity projection of this geometry.
    navigation_truth : aerotri.simulation.gnss.NavigationTruth or None
        With ``config.gnss``: the true per-strip GNSS shifts and drifts, the boresight and
        the lever arm (in the simulation frame).
    """

    config: SimulationConfig
    block: Block
    truth: Truth
    xy_exact_mm: np.ndarray = field(repr=False)
    xy_systematic_mm: np.ndarray = field(repr=False)
    frame: LocalFrame | None = field(default=None, repr=False)
    truth_local: Truth | None = field(default=None, repr=False)
    navigation_truth: NavigationTruth | None = field(default=None, repr=False)

    def readme(self, command: str | None = None) -> str:
        """The text of ``truth/README`` (:func:`truth_readme`)."""
        return truth_readme(self, command)


def simulate(cfg: SimulationConfig, *, window: bool = True) -> Simulation:
    """Simulate a block.

    Parameters
    ----------
    cfg : SimulationConfig
    window : bool
        Project each point only into the photos within :func:`window_radius` of it
        (the default; memory and time about linear in the photos).  False projects every
        point into every photo (quadratic; the reference the tests compare with).  Both
        give the same block, bit for bit.

    Returns
    -------
    Simulation
        Block, truth, blunders, and the error-free image coordinates.

    Raises
    ------
    SimulationError
        When the requested check points do not fit (more than the free points).
    """
    streams = dict(zip(_STREAMS, (np.random.default_rng(s) for s in
                                  np.random.SeedSequence(cfg.seed).spawn(len(_STREAMS)))))
    ns, n = cfg.n_strips, cfg.photos_per_strip
    extent = ((n - 1) * cfg.base_m, max((ns - 1) * cfg.strip_spacing_m, cfg.strip_spacing_m))
    surface = _terrain(streams["terrain"], cfg, extent)
    fl = _flight(cfg, streams)
    gp = _grid_points(cfg, streams, surface, fl.XY_cross, fl.ids_cross)
    # -- on the earth: the same plan in the local frame of the CRS (module docstring) ----
    frame, plan_to_local = None, None
    C, R, XYZ, C_crs, XYZ_crs = fl.C, fl.R, gp.XYZ, None, None
    if cfg.in_crs:
        frame, plan_to_local = _earth(cfg)
        XYZ, XYZ_crs = plan_to_local(XYZ[:, :2], XYZ[:, 2])   # ground points
        C, C_crs = plan_to_local(C[:, :2], C[:, 2])           # projection centres
        R = frame.rotation_crs_to_local(C_crs) @ R            # attitude in the CRS's axes
    film, (pi, pj, xy, sysx) = _images(cfg, streams, R, C, XYZ, gp, fl.n_cross, window)
    image, blunders, xy_exact, xy_sys, used_pts = _observations(cfg, streams, fl.photo_ids,
                                                                gp.pids, pi, pj, xy, sysx)
    measured = np.zeros(len(gp.pids), bool)
    measured[used_pts] = True
    ground, control_blunders = _ground_points(cfg, streams, gp, measured, XYZ, XYZ_crs, frame)
    C_out = C if frame is None else C_crs
    camera = Camera(id="camera", f_mm=float(cfg.f_mm), format_mm=cfg.format_mm,
                    sigma_mm=float(cfg.sigma_mm) if cfg.sigma_mm > 0 else CAMERA_SIGMA_FLOOR_MM)
    as_measured, interior = None, {}
    if cfg.pixel_size_mm is not None:
        camera, as_measured, interior, image = _measured_in_pixels(cfg, streams["scan"], camera,
                                                                image, film)
    navigation, nav_truth = simulate_navigation(cfg, streams["gnss"], streams["imu"],
                                                fl.strips, fl.photo_ids, C, R, frame)
    block = Block(name=cfg.name, description=_description(cfg, frame),
                  cameras={"camera": camera},
                  photo_camera={pid: "camera" for pid in fl.photo_ids}, strips=tuple(fl.strips),
                  image=image, ground=ground,
                  exterior=_exterior(cfg, fl, C_out, frame, plan_to_local),
                  sigma_xy_m=float(cfg.control_sigma_xy_m),
                  sigma_z_m=float(cfg.control_sigma_z_m), crs=cfg.crs,
                  measured=as_measured, interior=interior, navigation=navigation)
    truth_pts = np.sort(np.flatnonzero(measured))
    truth_pts = truth_pts[np.argsort(gp.pids[truth_pts], kind="stable")]
    kept = dict(photo_ids=tuple(fl.photo_ids), point_ids=tuple(gp.pids[truth_pts]),
                blunders=blunders, control_blunders=control_blunders, gaps=gp.gap_photos)
    truth = Truth(C_m=C_out, opk_rad=fl.opk,
                  XYZ_m=XYZ[truth_pts] if frame is None else XYZ_crs[truth_pts], **kept)
    truth_local = None
    if frame is not None:
        truth_local = Truth(C_m=C, opk_rad=matrix_to_opk(R), XYZ_m=XYZ[truth_pts], **kept)
    return Simulation(config=cfg, block=block, truth=truth, xy_exact_mm=xy_exact,
                      xy_systematic_mm=xy_sys, frame=frame, truth_local=truth_local,
                      navigation_truth=nav_truth)


@dataclass(frozen=True, eq=False)
class _Flight:
    """The flown photos: strips, ids, nominal centres (p, 3) and headings (p,), the true
    omega-phi-kappa (p, 3), centres (p, 3) and rotations (p, 3, 3); the cross strips'
    count and their own tie points (plan XY, ids)."""

    strips: list
    photo_ids: list
    C_nom: np.ndarray
    heading: np.ndarray
    opk: np.ndarray
    C: np.ndarray
    R: np.ndarray
    n_cross: int
    XY_cross: np.ndarray
    ids_cross: np.ndarray


def _flight(cfg: SimulationConfig, streams) -> _Flight:
    """Exterior orientation, strip and flight order (westward strips flown back when
    ``alternate``), the cross strips after the normal ones."""
    ns, n = cfg.n_strips, cfg.photos_per_strip
    X0, Y0 = cfg.origin_m
    strips, photo_ids, C_nom, heading = [], [], [], []
    for s in range(ns):
        west = cfg.alternate and s % 2 == 1
        order = range(n - 1, -1, -1) if west else range(n)
        ids = [photo_id(s + 1, k + 1) for k in range(n)]
        strips.append(Strip(id=str(s + 1), photos=tuple(ids)))
        photo_ids += ids
        C_nom += [(X0 + j * cfg.base_m, Y0 + s * cfg.strip_spacing_m,
                   cfg.terrain_Z_m + cfg.H_m) for j in order]
        heading += [np.pi if west else 0.0] * n
    cross, C_cross, heading_cross, XY_cross, ids_cross = cross_strip_plan(cfg)
    strips += [Strip(id=sid, photos=ids) for sid, ids in cross]
    photo_ids += [i for _, ids in cross for i in ids]
    C_nom = np.vstack([np.array(C_nom), C_cross])
    heading = np.concatenate([heading, heading_cross])
    p = len(photo_ids)
    # the cross strips draw from their own stream, after the normal photos' draws
    normal = _exterior_errors(cfg, streams["exterior"], p - len(C_cross))
    extra = _exterior_errors(cfg, streams["cross"], len(C_cross))
    tilt, swing, dC = (np.concatenate([a, b]) for a, b in zip(normal, extra))
    opk = np.column_stack([tilt, wrap_angle(heading + swing)])
    return _Flight(strips, photo_ids, C_nom, heading, opk, C_nom + dC,
                   opk_to_matrix(opk[:, 0], opk[:, 1], opk[:, 2]), len(C_cross), XY_cross,
                   ids_cross)


@dataclass(frozen=True, eq=False)
class _GridPoints:
    """Ground points before the CRS: the grid (row-major) then the cross strips' own
    points; ids, roles of the layout, gap flags, the photos at the gaps."""

    XYZ: np.ndarray
    pids: np.ndarray
    role: np.ndarray
    gap: np.ndarray
    gap_photos: tuple
    n_grid: int
    n_cols: int


def _grid_points(cfg: SimulationConfig, streams, surface, XY_cross, ids_cross) -> _GridPoints:
    """The grid of ground points on the terrain, jittered, with roles and gaps."""
    X0, Y0 = cfg.origin_m
    row_keys, col_keys = _grid(cfg)
    roles_grid = _roles(cfg, row_keys, col_keys)
    d = cfg.strip_spacing_m / 2
    rr, cc = np.meshgrid(np.arange(len(row_keys)), np.arange(len(col_keys)), indexing="ij")
    rr, cc = rr.ravel(), cc.ravel()
    jitter = cfg.jitter_mm * 1e-3 * cfg.scale
    XY = np.column_stack([X0 + col_keys[cc] * cfg.base_m / 6, Y0 + row_keys[rr] * d / 3])
    XY = XY + streams["points"].uniform(-jitter, jitter, XY.shape)
    XYZ = np.column_stack([XY, surface(XY[:, 0], XY[:, 1])])
    pids = np.array([point_id(r + 1, c + 1) for r, c in zip(rr, cc)], dtype=object)
    role = roles_grid[rr, cc]
    gap, gap_cols = _gap_nodes(cfg, streams["gaps"], row_keys, col_keys, roles_grid)
    n_grid = len(pids)
    if len(ids_cross):
        # the cross strips' own tie points, after the grid (its row-major indices stay)
        XY_cross = XY_cross + streams["cross"].uniform(-jitter, jitter, XY_cross.shape)
        XYZ = np.vstack([XYZ, np.column_stack([XY_cross, surface(*XY_cross.T)])])
        pids = np.concatenate([pids, ids_cross])
        role = np.concatenate([role, np.full(len(ids_cross), "", dtype=object)])
        gap = np.concatenate([gap, np.zeros(len(ids_cross), bool)])
    if len(set(pids.tolist())) != len(pids):     # two points under one id: one point's rays
        raise SimulationError("point ids are not unique (aerotri.simulation.point_id)")
    # photo number of the physical column j of strip s (westward strips are flown back)
    n = cfg.photos_per_strip
    gap_photos = tuple(photo_id(s, n + 1 - j if cfg.alternate and s % 2 == 0 else j)
                       for s, j in gap_cols)
    return _GridPoints(XYZ, pids, role, gap, gap_photos, n_grid, len(col_keys))


def _images(cfg: SimulationConfig, streams, R, C, XYZ, gp: _GridPoints, n_cross: int,
            window: bool):
    """Film deformations (p, 3) and the image coordinates of the candidate (photo, point)
    pairs that fall inside the frame: (pi, pj, xy exact, xy with systematic errors),
    vectorised over the pairs."""
    p = len(R)
    film = cfg.film_sigma * np.vstack([streams["film"].standard_normal((p - n_cross, 3)),
                                       streams["cross"].standard_normal((n_cross, 3))])
    half = np.array(cfg.format_mm) / 2
    pi, pj = _candidate_pairs(cfg, R, C, XYZ, film, window)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy, v = project_mm(R[pi], C[pi], XYZ[pj], cfg.f_mm, return_ray=True)
    ok = v[:, 2] < 0                      # the point is below the camera
    sysx = np.full_like(xy, np.nan)
    sysx[ok] = _systematic(xy[ok], cfg.k1_per_mm2, cfg.film_affinity, cfg.film_shear,
                           film[pi[ok]], lens_displacement(cfg, xy[ok]))
    with np.errstate(invalid="ignore"):
        inside = ok & np.all(np.abs(sysx) <= half, axis=1)
    inside &= ~gp.gap[pj]                 # tie points left out at the gaps
    rays = np.bincount(pj[inside], minlength=len(gp.pids))
    inside &= (rays >= 2)[pj]             # a point on one photo only carries no geometry
    return film, (pi[inside], pj[inside], xy[inside], sysx[inside])


def _observations(cfg: SimulationConfig, streams, photo_ids, pids, pi, pj, xy, sysx):
    """Observation rows in photo order (strip, flight), then point id: the measured
    ImageObservations (noise and blunders added), the blunders, the exact and systematic
    coordinates in row order, and the measured points (grid indices)."""
    pts_order = np.argsort(pids, kind="stable")
    rank = np.empty(len(pids), np.int64)
    rank[pts_order] = np.arange(len(pids))
    srt = np.lexsort((rank[pj], pi))
    op, oq = pi[srt], pj[srt]
    xy_exact, xy_sys = xy[srt], sysx[srt]
    n_obs = len(op)
    xy_obs = xy_sys + cfg.sigma_mm * streams["noise"].standard_normal((n_obs, 2))
    brng = streams["blunders"]
    n_bl = round(cfg.blunder_rate * n_obs)
    bl_rows = np.sort(brng.choice(n_obs, n_bl, replace=False)) if n_bl else np.zeros(0, int)
    ang = brng.uniform(0.0, 2 * np.pi, n_bl)
    bl_d = cfg.blunder_mm * np.column_stack([np.cos(ang), np.sin(ang)])
    xy_obs[bl_rows] += bl_d
    blunders = tuple(Blunder(photo_ids[op[r]], str(pids[oq[r]]), float(dx), float(dy))
                     for r, (dx, dy) in zip(bl_rows, bl_d))
    # index maps in first-seen order (what the reader rebuilds from the file)
    used_pts, first = np.unique(oq, return_index=True)
    seen = used_pts[np.argsort(first)]
    pos = np.full(len(pids), -1)
    pos[seen] = np.arange(len(seen))
    image = ImageObservations(photo_ids=tuple(photo_ids), point_ids=tuple(pids[seen]),
                              photo_idx=op, point_idx=pos[oq], xy_mm=xy_obs)
    return image, blunders, xy_exact, xy_sys, used_pts


def _ground_points(cfg: SimulationConfig, streams, gp: _GridPoints, measured, XYZ, XYZ_crs,
                   frame):
    """Control (roles of the layout, noise and blunders) and check points of the measured
    points: (GroundPoints, control blunders); with a CRS in its coordinates."""
    pids = gp.pids
    role = _move_lost_control(gp.role.copy(), measured, gp.n_cols)
    ctl = measured & (role != "")
    # check points from the grid only: a block with cross strips keeps the check points
    # of the same block without them
    free = np.flatnonzero(measured & (role == ""))
    free = free[free < gp.n_grid]
    free = free[np.argsort(pids[free], kind="stable")]
    if cfg.n_check > len(free):
        raise SimulationError(f"{cfg.n_check} check points requested but only {len(free)} "
                              "measured points are not control; lower n_check or use more "
                              "photos or tie_points")
    chk = np.sort(streams["check"].choice(free, cfg.n_check, replace=False)) \
        if cfg.n_check else np.zeros(0, int)
    role = role.copy()
    role[chk] = "check"
    g_idx = np.flatnonzero(ctl | np.isin(np.arange(len(pids)), chk))
    g_idx = g_idx[np.argsort(pids[g_idx], kind="stable")]
    g_roles = role[g_idx]
    g_xyz = XYZ[g_idx].copy()
    sig = np.tile([cfg.control_sigma_xy_m, cfg.control_sigma_xy_m, cfg.control_sigma_z_m],
                  (len(g_idx), 1))
    noise = sig * streams["control"].standard_normal(sig.shape)
    if cfg.control_noise:
        g_xyz[g_roles != "check"] += noise[g_roles != "check"]
    control_blunders, bad_rows = _control_blunders(cfg, streams["control_blunders"], g_roles,
                                                   pids[g_idx])
    for i, b in zip(bad_rows, control_blunders):
        g_xyz[i] += (b.dX_m, b.dY_m, b.dZ_m)
    if frame is None:
        g_xyz[g_roles == "horizontal", 2] = np.nan
        g_xyz[g_roles == "vertical", :2] = np.nan
    else:
        # in the CRS; noise added in local metres; ignored coordinates are kept
        noisy = g_roles != "check" if cfg.control_noise else np.zeros(len(g_idx), bool)
        noisy[bad_rows] = True
        g_local = g_xyz
        g_xyz = XYZ_crs[g_idx].copy()
        if np.any(noisy):
            g_xyz[noisy] = frame.to_crs(g_local[noisy])
    return (GroundPoints(ids=tuple(pids[g_idx]), roles=tuple(g_roles), XYZ_m=g_xyz,
                         sigma_m=sig), control_blunders)


def _exterior(cfg: SimulationConfig, fl: _Flight, C_out, frame, plan_to_local):
    """``exterior.csv`` as configured: the true one, the flight plan's, or none."""
    if cfg.exterior == "true":
        return Exterior(photo_ids=tuple(fl.photo_ids), XYZ_m=C_out, opk_rad=fl.opk)
    if cfg.exterior == "nominal":
        C_plan = fl.C_nom if frame is None else plan_to_local(fl.C_nom[:, :2],
                                                              fl.C_nom[:, 2])[1]
        return Exterior(photo_ids=tuple(fl.photo_ids), XYZ_m=C_plan,
                        opk_rad=np.column_stack([np.zeros((len(fl.photo_ids), 2)),
                                                 wrap_angle(fl.heading)]))
    return None


def _description(cfg: SimulationConfig, frame) -> str:
    description = cfg.description or (
        f"simulated: {cfg.n_strips} strips x {cfg.photos_per_strip} photos, "
        f"f = {cfg.f_mm:g} mm, H = {cfg.H_m:g} m, seed {cfg.seed}")
    if frame is not None and not cfg.description:
        lon, lat, h = cfg.origin_lonlat_h
        description += f", in {cfg.crs} (centre lon {lon:g}, lat {lat:g}, h {h:g} m)"
    return description


def _exterior_errors(cfg: SimulationConfig, rng, p: int):
    """Random deviations of ``p`` photos from the flight plan: tilts (omega, phi) shape
    (p, 2) and swing (p,) in radians, centre offsets (p, 3) metres."""
    tilt = np.radians(cfg.tilt_sigma_deg) * rng.standard_normal((p, 2))
    swing = (np.radians(cfg.kappa_sigma_deg) * rng.standard_normal(p)
             + np.radians(cfg.kappa_max_deg) * rng.uniform(-1.0, 1.0, p))
    dC = rng.standard_normal((p, 3)) * np.array([cfg.position_sigma_m, cfg.position_sigma_m,
                                                 cfg.height_sigma_m])
    return tilt, swing, dC


def _measured_in_pixels(cfg: SimulationConfig, rng, camera: Camera,
                        image: ImageObservations, film):
    """The camera model, measurements in pixels (and fiducials), the interior orientation
    and the photo coordinates the reader computes from them (same function, same numbers:
    the block read back from its files equals this one)."""
    digital = not cfg.fiducials
    size = tuple(round(v / cfg.pixel_size_mm) for v in cfg.format_mm) if digital else None
    model = CameraModel(camera.id, camera.f_mm, format_mm=camera.format_mm,
                        pixel_size_mm=float(cfg.pixel_size_mm), image_size_px=size,
                        fiducials_mm=fiducial_marks(cfg))
    camera = Camera(camera.id, camera.f_mm, format_mm=camera.format_mm,
                    sigma_mm=camera.sigma_mm, model=model)
    xy_px, (ph, ids, fid_px) = _scan(cfg, rng, image.xy_mm, image.photo_idx, film)
    measured = MeasuredImage(xy_px, tuple(image.photo_ids[i] for i in ph), tuple(ids),
                             fid_px)
    cams = {camera.id: camera}
    photo_camera = dict.fromkeys(image.photo_ids, camera.id)
    xy_mm, interior = block_photo_coordinates(cams, photo_camera, image.photo_ids,
                                              image.photo_idx, xy_px, measured.fiducials_by_photo())
    image = ImageObservations(image.photo_ids, image.point_ids, image.photo_idx,
                              image.point_idx, xy_mm)
    return camera, measured, interior, image


def _control_blunders(cfg: SimulationConfig, rng, roles, ids):
    """``control_blunders`` gross errors on control points whose role uses the coordinate.

    Returns
    -------
    blunders : tuple of ControlBlunder
    rows : ndarray of int
        Their rows in ``roles`` (the written ground points).
    """
    if cfg.control_blunders == 0:
        return (), np.zeros(0, int)
    uses = ("control", "vertical") if cfg.control_blunder_axis == "z" else ("control",
                                                                             "horizontal")
    cand = np.flatnonzero(np.isin(roles, uses))
    if cfg.control_blunders > len(cand):
        raise SimulationError(f"{cfg.control_blunders} control blunders requested but only "
                              f"{len(cand)} control points use {cfg.control_blunder_axis}")
    rows = np.sort(rng.choice(cand, cfg.control_blunders, replace=False))
    size = cfg.control_blunder_m
    if cfg.control_blunder_axis == "z":
        d = [(0.0, 0.0, size * rng.choice((-1.0, 1.0))) for _ in rows]
    else:
        ang = rng.uniform(0.0, 2 * np.pi, len(rows))
        d = [(size * np.cos(a), size * np.sin(a), 0.0) for a in ang]
    return (tuple(ControlBlunder(str(ids[i]), float(dx), float(dy), float(dz))
                  for i, (dx, dy, dz) in zip(rows, d)), rows)


def truth_readme(sim: Simulation, command: str | None = None) -> str:
    """Text of truth/README: how the block was made."""
    cfg, t, blk = sim.config, sim.truth, sim.block
    roles = {}
    for r in blk.ground.roles:
        roles[r] = roles.get(r, 0) + 1
    out = [f"Simulated block {cfg.name!r} (aerotri.simulate).", ""]
    if command:
        out += ["Made by (run in the directory that holds the block):", f"    {command}", ""]
    out += [f"Seed: {cfg.seed}",
            f"Image noise: {cfg.sigma_mm!r} mm per coordinate (normal, independent)",
            (f"Systematic image errors: radial distortion k1 = {cfg.k1_per_mm2!r} mm^-2 "
            "(x += x k1 r^2); film deformation: affinity "
            f"{cfg.film_affinity!r}, shear {cfg.film_shear!r}, per-photo random sigma "
            f"{cfg.film_sigma!r} (x' = (1 + affinity + e_x) x + (shear + e_s) y, "
            "y' = (1 + e_y) y)"
             + (f"; named lens errors {cfg.systematic} (aerotri.adjust.calibration, "
                "displacing the ideal point before the film deformation)"
                if cfg.systematic else "")),
            *([f"Fiducials: {cfg.fiducials} marks measured with noise "
               f"{cfg.fiducial_sigma_mm!r} mm, scanned at {cfg.pixel_size_mm!r} mm (FORMAT v2, "
               "pixels; the interior orientation removes the film deformation)"]
              if cfg.fiducials else
              [f"Digital camera: pixels of {cfg.pixel_size_mm!r} mm (FORMAT v2)"]
              if cfg.pixel_size_mm is not None else []),
            (f"Blunders: rate {cfg.blunder_rate!r}, size {cfg.blunder_mm!r} mm, "
            f"{len(t.blunders)} injected (listed below and in blunders.csv)"),
            *([f"GNSS: antenna noise {cfg.gnss_sigma_xy_m!r} m (plan), {cfg.gnss_sigma_z_m!r} m "
               f"(height), per-strip shift sigma {cfg.gnss_shift_m!r} m, drift sigma "
               f"{cfg.gnss_drift_m_per_s!r} m/s, lever arm {list(cfg.gnss_lever_arm_m)} m; "
               "true corrections in gnss.csv"] if cfg.gnss else []),
            *([f"IMU: noise {cfg.imu_sigma_deg!r} deg, boresight "
               f"{list(cfg.imu_boresight_deg)} deg (omega, phi, kappa; in imu.csv)"]
              if cfg.imu else []),
            f"Control: layout {cfg.control!r}, "
            + ("noisy" if cfg.control_noise else "exact truth")
            + f" (sigma_xy {cfg.control_sigma_xy_m!r} m, sigma_z {cfg.control_sigma_z_m!r} m); "
            "check points exact truth",
            "Ground points by role: " + ", ".join(f"{k} {v}" for k, v in sorted(roles.items())),
            (f"Photos: {len(t.photo_ids)}, measured points: {len(t.point_ids)}, "
            f"observations: {len(blk.image)}"),
            (f"Base {cfg.base_m!r} m, strip spacing {cfg.strip_spacing_m!r} m, "
            f"photo scale 1:{cfg.scale:g}"),
            "",
            ("Conventions: photo x along the flight, y left, ray (x, y, -f) mm; "
            "R = Rx(omega) Ry(phi) Rz(kappa) maps photo to ground (aerotri/rotations.py); "
            "angles in exterior.csv in degrees."),
            "",
            ("Files: exterior.csv (photo,X,Y,Z,omega,phi,kappa), points.csv (point,X,Y,Z of "
            "every measured point), blunders.csv (photo,point,dx,dy mm)."),
            ""]
    if cfg.in_crs:
        lon, lat, h = cfg.origin_lonlat_h
        out += [(f"Ground CRS: {cfg.crs} (X easting or longitude, Y northing or latitude, Z "
                "height over the CRS's ellipsoid, or its vertical datum for a compound CRS)."),
                ("Simulated on the curved earth in the local east-north-up frame at lon "
                 f"{lon!r}, lat {lat!r}, ellipsoidal height {h!r} m (aerotri.crs.LocalFrame); "
                 "terrain and flying heights are CRS heights, the strips run along grid "
                 "east at the origin."),
                ("Exterior angles (here and in exterior.csv) are relative to the CRS's axes "
                 "at each projection centre: grid east, grid north (true east and north for "
                 "a geographic CRS) and the ellipsoid normal; LocalFrame.opk_to_local turns "
                 "them into the local frame."),
                ("Partial control carries the true values of the coordinates its role "
                 "ignores, so that it converts to the local frame exactly."),
                ""]
    out += ["All parameters:"]
    defaults = SimulationConfig()
    out += [f"    {f.name} = {getattr(cfg, f.name)!r}" for f in fields(cfg)
            if (cfg.in_crs or f.name not in ("crs", "origin_lonlat_h"))
            and (f.name not in FAULT_FIELDS + CAMERA_FIELDS + GNSS_FIELDS
                 or getattr(cfg, f.name) != getattr(defaults, f.name))]
    out += ["", "Injected blunders (photo point dx_mm dy_mm):"]
    out += [f"    {b.photo} {b.point} {b.dx_mm!r} {b.dy_mm!r}" for b in t.blunders] or ["    none"]
    if t.control_blunders:
        out += ["", "Control blunders (point dX_m dY_m dZ_m, added to ground_points.csv; also "
                "in control_blunders.csv):"]
        out += [f"    {b.point} {b.dX_m!r} {b.dY_m!r} {b.dZ_m!r}" for b in t.control_blunders]
    if t.gaps:
        out += ["", "Triple-overlap gaps (photos whose two models share fewer than two points; "
                "also in gaps.csv):"]
        out += [f"    {p}" for p in t.gaps]
    return "\n".join(out) + "\n"
