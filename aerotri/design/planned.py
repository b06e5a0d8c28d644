"""A planned block turned into a :class:`aerotri.block.Block` whose image points are
predicted by collinearity (the files: :mod:`aerotri.io.planned`).

Points.  Control and check points come from ``ground_points.csv``; tie points from
``tie_points.csv``, or, without it, in the standard (von Gruber) positions of every model: at
the nadir points of its two photos and half-way, on the strip axis and half a strip spacing
to either side; points of neighbouring models and strips that fall together are merged, and
a position taken by a control or check point is left to it.

Heights.  A generated tie point, and a horizontal control point without Z, gets the height
of the DEM at its X, Y (bilinear, :meth:`aerotri.terrain.DemGrid.heights_m`), or the
terrain height where there is no DEM or the point is off it (a warning counts those).  The
terrain height is ``terrain_Z_m`` if given, else the median height of the DEM, else that of
the ground points.

CRS.  With ``[ground] crs`` everything above is done in the CRS (the DEM is in it too), then
the block is moved into the local topocentric frame exactly as a measured block is
(:func:`aerotri.pipeline.frame.localize`, same origin: so ``aerotri block`` on the
measurements of the same design adjusts in the same frame), and the image points are
predicted there.  Predicted sigmas are then in the local east, north, up axes, as ``aerotri
block``'s; point coordinates are reported back in the CRS.

Every point is projected into every photo (``v = R^T (X - C)``, ``x = -f v_x / v_z``,
``y = -f v_y / v_z``, :mod:`aerotri.geometry.rotations`); it is measured where it falls inside the
frame format.  With an ``image_points.csv`` (and not ``geometry_only``) the measured pairs
(photo, point) are kept instead, their coordinates predicted all the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from aerotri.block import Block, Exterior, GroundPoints, ImageObservations
from aerotri.crs import LocalFrame
from aerotri.diagnostics import Diagnostic, note, warning
from aerotri.errors import AerotriError
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.io.planned import PlannedFiles, read_planned_files
from aerotri.model import intersect_rays
from aerotri.network import Network
from aerotri.pipeline.frame import localize
from aerotri.terrain import DemGrid

MERGE_FRACTION = 0.25
"""Generated tie points closer than this fraction of the half strip spacing are one point."""


@dataclass(frozen=True, eq=False)
class PlannedBlock:
    """A planned block with predicted (error-free) image points.

    Attributes
    ----------
    block : Block
        Image points predicted by collinearity (plus the principal point, as measured);
        in the local frame (``crs`` None) when the design has a CRS.
    planned : Network
        The planned photos and every point that is measured, in the block's frame: the
        true values of the pre-analysis (the linearisation point).
    terrain_Z_m : float
        Height of points without one that are off the DEM (or of all, without a DEM).
    generated_ties : int
        Tie points put in standard positions (0 with ``tie_points.csv``).
    warnings : tuple of aerotri.diagnostics.Diagnostic
    frame : LocalFrame
        From the block's frame to the design's CRS (identity without a CRS).
    crs : str or None
        The design's ``[ground] crs``.
    dem : DemGrid or None
        The DEM the heights came from.
    """

    block: Block
    planned: Network
    terrain_Z_m: float
    generated_ties: int = 0
    warnings: tuple[Diagnostic, ...] = field(default=())
    frame: LocalFrame = field(default_factory=LocalFrame.identity)
    crs: str | None = None
    dem: DemGrid | None = None

    @property
    def terrain_Z_local_m(self) -> float:
        """The terrain height in the block's frame (at the frame's origin)."""
        if self.frame.is_identity:
            return self.terrain_Z_m
        o = np.array([[*self.frame.origin_crs[:2], self.terrain_Z_m]])
        return float(self.frame.to_local(o)[0, 2])

    def XYZ_crs_m(self, XYZ_m) -> np.ndarray:
        """Coordinates of the block's frame, shape (n, 3), in the design's CRS."""
        XYZ_m = np.asarray(XYZ_m, float).reshape(-1, 3)
        return XYZ_m if self.frame.is_identity else self.frame.to_crs(XYZ_m)


def _standard_ties(strips, C_by_photo, half_spacing_m):
    """X, Y of tie points at the standard positions of every model (module docstring)."""
    pts = []
    for s in strips:
        for left, right in zip(s.photos[:-1], s.photos[1:]):
            a, b = C_by_photo[left][:2], C_by_photo[right][:2]
            along = b - a
            n = np.array([-along[1], along[0]]) / max(np.linalg.norm(along), 1e-9)
            for t in (0.0, 0.5, 1.0):
                for row in (-1.0, 0.0, 1.0):
                    pts.append(a + t * along + row * half_spacing_m * n)
    if not pts:
        return np.zeros((0, 2))
    P = np.array(pts)
    # merge the copies of a point shared by neighbouring models and strips
    tree = cKDTree(P)
    label = np.arange(len(P))
    for i, j in sorted(tree.query_pairs(MERGE_FRACTION * half_spacing_m)):
        ri, rj = label[i], label[j]
        label[label == max(ri, rj)] = min(ri, rj)
    groups = np.unique(label)
    return np.array([P[label == g].mean(axis=0) for g in groups])


def _half_spacing(strips, C_by_photo, frame_y_m):
    """Half the distance between neighbouring strip axes (median), or 40 % of the frame
    across on the ground for a single strip."""
    if len(strips) < 2:
        return 0.4 * frame_y_m
    d = []
    for s in strips:
        own = np.array([C_by_photo[p][:2] for p in s.photos])
        other = np.array([C_by_photo[p][:2] for t in strips if t.id != s.id for p in t.photos])
        dist = np.linalg.norm(own[:, None, :] - other[None, :, :], axis=2).min(axis=1)
        d.append(np.median(dist))
    return 0.5 * float(np.median(d))


def _heights(files: PlannedFiles, XY, terrain_Z_m, warnings, what):
    """Heights of points at ``XY`` (CRS), shape (n,): the DEM's, the terrain height off it."""
    Z = np.full(len(XY), float(terrain_Z_m))
    if files.dem is None or not len(XY):
        return Z
    z = files.dem.heights_m(XY)
    off = ~np.isfinite(z)
    if off.any():
        warnings.append(warning("plan.off_dem", f"{int(off.sum())} {what} off the DEM "
                                f"{files.dem.source} (or next to a node without data): "
                                f"terrain height {terrain_Z_m:g} m",
                                figures={"n_points": int(off.sum()),
                                         "terrain_Z_m": terrain_Z_m}))
    return np.where(off, Z, z)


def _terrain_height(files: PlannedFiles, g_xyz, terrain_Z_m):
    if terrain_Z_m is not None:
        return float(terrain_Z_m)
    if files.dem is not None:
        return files.dem.median_height_m()
    known = g_xyz[np.isfinite(g_xyz[:, 2]), 2]
    if not known.size:
        raise AerotriError(f"{files.path}: no ground point has a height; give the terrain "
                           "height (--terrain-z) or a DEM (--dem)")
    return float(np.median(known))


def _points_crs(files: PlannedFiles, terrain_Z_m, warnings):
    """Every point of the design in the CRS: ids, X, Y, Z (n, 3), the number of generated
    tie points, the terrain height, the ground points' full coordinates (k, 3)."""
    ground, photos = files.ground, files.photos
    ex = files.exterior
    C_by = dict(zip(photos, ex.XYZ_m[[ex.get(p) for p in photos]]))
    # every ground point with its full coordinates (approximate where the role ignores them)
    g_xyz = np.where(np.isfinite(ground.XYZ_m), ground.XYZ_m, ground.approx_m)
    terrain_Z_m = _terrain_height(files, g_xyz, terrain_Z_m)
    tie_pos = {p: i for i, p in enumerate(files.tie_ids)}
    no_xy = ~np.all(np.isfinite(g_xyz[:, :2]), axis=1)
    for i in np.flatnonzero(no_xy):
        t = tie_pos.get(ground.ids[i])
        if t is None:
            raise AerotriError(f"{files.path / 'ground_points.csv'}: vertical point "
                               f"{ground.ids[i]} needs approximate X, Y (give them in the "
                               "file or in tie_points.csv)")
        g_xyz[i, :2] = files.tie_xyz_m[t, :2]
    no_z = ~np.isfinite(g_xyz[:, 2])
    g_xyz[no_z, 2] = _heights(files, g_xyz[no_z, :2], terrain_Z_m, warnings,
                              "ground point(s) without Z")
    extra = [(p, files.tie_xyz_m[i]) for i, p in enumerate(files.tie_ids)
             if ground.get(p) is None]
    generated = 0
    if not files.tie_ids and files.measured is None:
        cams = files.cameras
        # frame size across the strip on the ground: format (mm) x height (m) / f (mm)
        fmt_y = float(np.median([c.format_mm[1] * (C_by[p][2] - terrain_Z_m) / c.f_mm
                                 for p, c in cams.items()]))
        half = _half_spacing(files.meta["strips"], C_by, fmt_y)
        gen = _standard_ties(files.meta["strips"], C_by, half)
        if len(gen) and len(g_xyz):
            # a control or check point in a standard position is that tie point already
            near, _ = cKDTree(g_xyz[:, :2]).query(gen)
            gen = gen[near > MERGE_FRACTION * half]
        Z = _heights(files, gen, terrain_Z_m, warnings, "generated tie point(s)")
        extra = [(f"T{k + 1:05d}", np.array([*XY, z])) for k, (XY, z) in enumerate(zip(gen, Z))]
        generated = len(extra)
    ids = list(ground.ids) + [p for p, _ in extra]
    X = np.vstack([g_xyz, np.array([X for _, X in extra]).reshape(-1, 3)])
    return ids, X, generated, terrain_Z_m, g_xyz


def _in_frame(files: PlannedFiles, g_xyz):
    """Ground points and exterior orientation in the frame of the adjustment, and the
    frame: the CRS's local frame as :func:`aerotri.pipeline.frame.localize` builds it for a
    measured block (the ground points' coordinates that their role ignores are given
    their planned values, so that they convert exactly)."""
    m = files.meta
    ground = files.ground
    rows = [files.exterior.get(p) for p in files.photos]
    ext = Exterior(tuple(files.photos), files.exterior.XYZ_m[rows], files.exterior.opk_rad[rows])
    if m["crs"] is None:
        gp = GroundPoints(ids=ground.ids, roles=ground.roles, XYZ_m=ground.XYZ_m,
                          sigma_m=ground.sigma_m, approx_m=ground.approx_m)
        return gp, ext, LocalFrame.identity()
    gp = GroundPoints(ids=ground.ids, roles=ground.roles, XYZ_m=ground.XYZ_m,
                      sigma_m=ground.sigma_m, approx_m=g_xyz)
    empty = ImageObservations(photo_ids=(), point_ids=(), photo_idx=np.zeros(0, int),
                              point_idx=np.zeros(0, int), xy_mm=np.zeros((0, 2)))
    crs_block = Block(name=m["name"], cameras=m["cameras"], photo_camera=m["photo_camera"],
                      strips=m["strips"], image=empty, ground=gp, exterior=ext, crs=m["crs"])
    local, frame = localize(crs_block)
    return local.ground, local.exterior, frame


def _intersect_measured(files: PlannedFiles, ids, X_all, R, C, m_ph, m_pt, warnings):
    """The measured points without planned coordinates (the tie points of a measured
    block), intersected from their measured image coordinates with the planned exterior
    orientation (least squares over their rays, :func:`aerotri.model.intersect_rays`):
    ``ids`` and ``X_all`` with them appended.  Points on one photo stay out."""
    known = set(ids)
    new = sorted({q for q in m_pt if q not in known})
    ppos = {p: i for i, p in enumerate(files.photos)}
    rows = [k for k, (a, q) in enumerate(zip(m_ph, m_pt)) if q in set(new) and a in ppos]
    if not rows:
        return ids, X_all
    npos = {q: j for j, q in enumerate(new)}
    ph = np.array([ppos[m_ph[k]] for k in rows], int)
    cams = [files.cameras[files.photos[i]] for i in ph]
    pp = np.array([[c.x0_mm, c.y0_mm] for c in cams])
    xy = np.asarray(files.measured["xy"], float)[rows] - pp
    X = intersect_rays(R[ph], C[ph], xy, np.array([c.f_mm for c in cams]),
                       np.array([npos[m_pt[k]] for k in rows], int), len(new))
    ok = np.all(np.isfinite(X), axis=1)
    if ok.any():
        warnings.append(note("plan.ties_intersected", f"{int(ok.sum())} measured point(s) "
                             "without planned coordinates intersected from their image "
                             "coordinates with the planned exterior orientation",
                             figures={"n_points": int(ok.sum())}))
    return (list(ids) + [q for q, g in zip(new, ok) if g],
            np.vstack([X_all, X[ok]]))


def predict_planned_block(files: PlannedFiles, *,
                          terrain_Z_m: float | None = None) -> PlannedBlock:
    """Points, heights, frame and predicted image points of a planned block (module
    docstring).

    Raises
    ------
    AerotriError
        No height for generated points (no DEM, no ground point with a height and no
        ``terrain_Z_m``), a vertical point without approximate X, Y.
    """
    warnings: list[Diagnostic] = []
    meta, photos, cams = files.meta, files.photos, files.cameras
    ids, X_crs, generated, terrain_Z_m, g_xyz = _points_crs(files, terrain_Z_m, warnings)
    gp, ext, frame = _in_frame(files, g_xyz)
    X_all = X_crs if frame.is_identity else frame.to_local(X_crs)
    C = ext.XYZ_m
    R = opk_to_matrix(*ext.opk_rad.T)

    f = np.array([cams[p].f_mm for p in photos])
    measured = files.measured
    if measured is None:
        ph, pt = np.meshgrid(np.arange(len(photos)), np.arange(len(ids)), indexing="ij")
        ph, pt = ph.ravel(), pt.ravel()
    else:
        ppos = {p: i for i, p in enumerate(photos)}
        m_ph = [measured["photo_ids"][k] for k in measured["photo_idx"]]
        m_pt = [measured["point_ids"][k] for k in measured["point_idx"]]
        ids, X_all = _intersect_measured(files, ids, X_all, R, C, m_ph, m_pt, warnings)
        qpos = {p: i for i, p in enumerate(ids)}
        keep = [k for k, (a, b) in enumerate(zip(m_ph, m_pt)) if a in ppos and b in qpos]
        lost = sorted({m_pt[k] for k in range(len(m_pt)) if m_pt[k] not in qpos})
        if lost:
            warnings.append(warning("plan.points_without_coordinates", f"{len(lost)} measured "
                                    "point(s) without planned coordinates left out (give them "
                                    f"in tie_points.csv): {', '.join(lost[:10])}",
                                    points=lost))
        ph = np.array([ppos[m_ph[k]] for k in keep], int)
        pt = np.array([qpos[m_pt[k]] for k in keep], int)
    xy, v = project_mm(R[ph], C[ph], X_all[pt], f[ph], return_ray=True)
    fmt = np.array([cams[photos[i]].format_mm for i in ph]).reshape(-1, 2)
    inside = (v[:, 2] < 0) & np.all(np.abs(xy) <= fmt / 2, axis=1)
    if measured is not None and not inside.all():
        warnings.append(warning("plan.observations_outside_frame",
                                f"{int((~inside).sum())} measured observation(s) fall outside "
                                "the frame of the planned photo: left out",
                                figures={"n_observations": int((~inside).sum())}))
    ph, pt, xy = ph[inside], pt[inside], xy[inside]
    # a tie point needs two rays; control one (its prior fixes the rest)
    n_ground = len(files.ground.ids)
    rays = np.bincount(pt, minlength=len(ids))
    is_ground = np.arange(len(ids)) < n_ground
    useful = (rays >= 2) | (is_ground & (rays >= 1))
    # generated tie points outside the block simply go; points of the files are reported
    dropped = [ids[j] for j in np.flatnonzero(~useful) if j < len(ids) - generated]
    if dropped:
        warnings.append(warning("plan.single_ray_points", f"{len(dropped)} point(s) on fewer "
                                f"than two photos left out: {', '.join(dropped[:10])}"
                                f"{' ...' if len(dropped) > 10 else ''}", points=dropped))
    sel = useful[pt]
    ph, pt, xy = ph[sel], pt[sel], xy[sel]
    order = np.lexsort((pt, ph))
    ph, pt, xy = ph[order], pt[order], xy[order]
    pp = np.array([[cams[photos[i]].x0_mm, cams[photos[i]].y0_mm] for i in ph]).reshape(-1, 2)
    used_pts = np.flatnonzero(useful)
    new_idx = -np.ones(len(ids), int)
    new_idx[used_pts] = np.arange(len(used_pts))
    obs = ImageObservations(photo_ids=tuple(photos), point_ids=tuple(ids[j] for j in used_pts),
                            photo_idx=ph, point_idx=new_idx[pt], xy_mm=xy + pp)
    block = Block(name=meta["name"], description=meta["description"], cameras=meta["cameras"],
                  photo_camera=meta["photo_camera"], strips=meta["strips"], image=obs,
                  ground=gp, exterior=ext, crs=None, sigma_xy_m=meta["sigma_xy_m"],
                  sigma_z_m=meta["sigma_z_m"], path=str(files.path))
    planned = Network(tuple(photos), R, C, tuple(ids[j] for j in used_pts), X_all[used_pts],
                      frame="ground")
    return PlannedBlock(block, planned, float(terrain_Z_m), generated, tuple(warnings),
                        frame, meta["crs"], files.dem)


def read_planned_block(path, *, terrain_Z_m: float | None = None,
                       geometry_only: bool = False, dem=None) -> PlannedBlock:
    """Read a planned block directory (:mod:`aerotri.io.planned`) and predict its image
    points (module docstring).

    Parameters
    ----------
    path : str or Path
    terrain_Z_m : float, optional
        Terrain height (default: the DEM's median height, else the ground points').
    geometry_only : bool
        Ignore an ``image_points.csv`` (predict which photo sees which point).
    dem : DemGrid or str or Path, optional
        A DEM instead of the directory's ``dem.asc`` / ``dem.csv``.

    Raises
    ------
    BlockFormatError
        A missing or malformed file (file, line, field named).
    AerotriError
        Photos without a planned exterior orientation, a camera without a frame format,
        no height for generated points.
    """
    files = read_planned_files(path, geometry_only=geometry_only, dem=dem)
    return predict_planned_block(files, terrain_Z_m=terrain_Z_m)
