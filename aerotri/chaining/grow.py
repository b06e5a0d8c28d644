"""Start values by block growing: what strip chaining cannot reach.

Strip chaining (:mod:`aerotri.chaining.block`) needs every connection of a strip and, for
one strip at least, enough control of its own.  Where that fails, :func:`grow_block`
builds the start values from the pieces that do chain, then grows them photo by photo:

1. pieces: the models that solved are chained strip by strip with strip chaining's own
   connections, cut only where a connection fails (:func:`_strip_pieces`); each chained
   run, and each model left alone, is a piece (photos and points in its own frame);
   pieces are merged greedily, the pair with the most common points and projection
   centres first, by a 7-parameter similarity (Huber-reweighted with five common points
   or more), in and across strips;
2. ground: every piece whose control determines a similarity is put on the ground,
   the one with the most control first; with ``exterior.csv`` its photos are on the
   ground from the start;
3. growth, most connected photo first: a photo that sees at least :data:`MIN_RESECTION`
   points with ground coordinates (control, or points already intersected) is resected
   (a 2-D similarity of its image to the ground plane for the start, then Gauss-Newton on
   the collinearity equations with Huber weights); then every point seen from two oriented
   photos or more is intersected (least squares of its rays); repeat until no photo is
   added.

A photo that stays without a start value is named with what it lacks
(:class:`aerotri.errors.DegenerateGeometryError`); points seen from fewer than two oriented
photos are left out of the network (the bundle leaves them out too) with a warning.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aerotri.chaining.orient import control_of
from aerotri.chaining.strip import connect_strips
from aerotri.diagnostics import Diagnostic, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.collinearity import jacobian_pose, project_mm
from aerotri.geometry.robust import HUBER_K_START, huber_weight, robust_scale
from aerotri.geometry.rotations import opk_to_matrix, rotvec_to_matrix
from aerotri.geometry.similarity import Similarity, fit_similarity
from aerotri.model import StereoModel, intersect_rays
from aerotri.network import Network

MIN_COMMON = 3
"""Fewest common points and centres to merge two pieces."""
MIN_RESECTION = 6
"""Fewest known ground points a photo must see to be resected (6: a blunder can be
told)."""
HUBER_K = HUBER_K_START
"""Huber's k of the resection (in robust scales of the image residuals)."""
RESECTION_MAX_RMS_MM = 1.0
"""Largest robust RMS image residual (mm) of a resection taken in a first pass.  The
ground points a photo is resected from carry the start values' errors (metres: ~0.1 mm
in the image at 1:8,000); a resection that fits worse than 1 mm stands on blunders
(measured at 1,000 photos with 5 % blunders of 0.5 mm: median 0.13 mm, the diverged ones
33 mm to 6 m) and waits for more points."""
HEIGHT_TOLERANCE = 0.5
"""When no photo passes :data:`RESECTION_MAX_RMS_MM` any more, a resection is taken when
its pose is plausible: height above its points within this fraction of the oriented
photos' median height, centre within two such heights of its points (a diverged
resection lands kilometres away)."""
MIN_RAY_ANGLE_RAD = 0.02
"""Rays closer than this (about 1 degree) do not intersect a point."""
MIN_EIGENVALUE = float(np.sin(MIN_RAY_ANGLE_RAD) ** 2 / 2)
""":data:`MIN_RAY_ANGLE_RAD` as the smallest eigenvalue of a point's normal matrix
(:func:`aerotri.model.intersect_rays`)."""


class StartFrom(enum.Enum):
    """Where a photo's start value came from."""

    PIECE = "piece"
    EXTERIOR = "exterior"
    RESECTION = "resection"
    NEIGHBOURS = "between its strip neighbours"


@dataclass(frozen=True)
class Placement:
    """How one photo got its start value (``n_points``: the points of its resection)."""

    kind: StartFrom
    n_points: int = 0

    def __str__(self) -> str:
        if self.kind is StartFrom.RESECTION:
            return f"resection ({self.n_points} points)"
        return self.kind.value


PIECE, EXTERIOR, NEIGHBOURS = (Placement(k) for k in (StartFrom.PIECE, StartFrom.EXTERIOR,
                                                      StartFrom.NEIGHBOURS))


@dataclass(frozen=True, eq=False)
class GrownBlock:
    """What :func:`grow_block` returns.

    Attributes
    ----------
    network : Network
        Photos and points in the ground frame.
    how : dict of str to Placement
        How each photo got its start value (:class:`StartFrom`: a piece, exterior.csv, a
        resection on n points, between its strip neighbours).
    warnings : tuple of aerotri.diagnostics.Diagnostic
    """

    network: Network
    how: dict[str, Placement]
    warnings: tuple[Diagnostic, ...] = ()

    def __repr__(self) -> str:
        return (f"GrownBlock({len(self.network.photo_ids)} photos, "
                f"{len(self.network.point_ids)} points, {len(self.warnings)} warnings)")


class _Piece:
    """Photos and points in one frame (mutable while the pieces merge)."""

    def __init__(self, photos: dict, points: dict):
        self.photos = photos        # id -> (R (3, 3), C (3,))
        self.points = points        # id -> X (3,)

    def transform(self, t: Similarity) -> None:
        self.photos = {p: (t.rotate(R[None])[0], t.apply(C[None])[0])
                       for p, (R, C) in self.photos.items()}
        ids = list(self.points)
        if ids:
            X = t.apply(np.array([self.points[p] for p in ids]))
            self.points = dict(zip(ids, X))


def _pieces(models: Sequence[StereoModel]) -> list[_Piece]:
    return [_Piece({m.left: (np.asarray(m.R_left), np.asarray(m.C_left)),
                    m.right: (np.asarray(m.R_right), np.asarray(m.C_right))},
                   dict(zip(m.point_ids, np.asarray(m.XYZ))))
            for m in models if len(m.point_ids)]


def _strip_pieces(models: Sequence[StereoModel]) -> list[_Piece]:
    """Pieces of the runs of consecutive models of each strip that chain (strip chaining's
    own connections: triple-overlap points and the shared projection centre); a run is cut
    where a connection fails, and a model left alone is a piece of its own.

    Every connection is tested on its own first (a connection depends on its two models
    only), so one failing connection costs its strip one cut, not the whole strip."""
    by_strip: dict[str, list] = {}
    for m in models:
        if len(m.point_ids):
            by_strip.setdefault(m.strip, []).append(m)
    # in flight order; two models that share no photo (one missing between them) fail
    # their connection like any other
    runs = [(sid, sorted(ms, key=lambda m: m.index)) for sid, ms in by_strip.items()]
    pairs = [(sid, run[k - 1:k + 1]) for sid, run in runs for k in range(1, len(run))]
    ok = iter([not isinstance(r, Exception) for r in connect_strips(pairs)])
    cut: list[tuple[str, list]] = []
    for sid, run in runs:
        part = [run[0]]
        for m in run[1:]:
            if next(ok):
                part.append(m)
            else:
                cut.append((sid, part))
                part = [m]
        cut.append((sid, part))
    chained = [c for c in cut if len(c[1]) > 1]
    pieces = _pieces([ms[0] for _, ms in cut if len(ms) == 1])
    for net in connect_strips(chained):
        if isinstance(net, Exception):      # not expected: every connection passed alone
            raise net
        n = net.network
        pieces.append(_Piece({p: (R, C) for p, R, C in zip(n.photo_ids, n.R_photo_to_frame,
                                                           n.C_m)},
                             dict(zip(n.point_ids, n.XYZ_m))))
    return pieces


def _common(a: _Piece, b: _Piece):
    pts = [p for p in b.points if p in a.points]
    phs = [p for p in b.photos if p in a.photos]
    return pts, phs


def _merge_pieces(pieces: list[_Piece]) -> list[_Piece]:
    """Greedy merging, most common entities first (see the module docstring)."""
    pieces = list(pieces)
    while len(pieces) > 1:
        owner: dict[str, list[int]] = {}
        for k, pc in enumerate(pieces):
            for p in pc.points:
                owner.setdefault(p, []).append(k)
        counts: dict[tuple[int, int], int] = {}
        for ks in owner.values():
            for i in range(len(ks)):
                for j in range(i + 1, len(ks)):
                    counts[(ks[i], ks[j])] = counts.get((ks[i], ks[j]), 0) + 1
        merged = False
        for (i, j), _ in sorted(counts.items(), key=lambda kv: -kv[1]):
            a, b = pieces[i], pieces[j]
            if len(b.points) + len(b.photos) > len(a.points) + len(a.photos):
                a, b, i, j = b, a, j, i
            pts, phs = _common(a, b)
            if len(pts) + len(phs) < MIN_COMMON:
                continue
            src = np.array([b.points[p] for p in pts] + [b.photos[p][1] for p in phs])
            dst = np.array([a.points[p] for p in pts] + [a.photos[p][1] for p in phs])
            fit = fit_similarity(src, dst, robust="huber" if len(src) >= 5 else "none")
            if not fit.ok:
                continue
            b.transform(fit.transform)
            for p, X in b.points.items():
                a.points[p] = 0.5 * (a.points[p] + X) if p in a.points else X
            for p, pose in b.photos.items():
                a.photos.setdefault(p, pose)
            del pieces[j]
            merged = True
            break
        if not merged:
            break
    return pieces


def _ground_pieces(pieces, ground):
    """Every piece its control orients, in the ground frame, most control first."""
    out = []
    for pc in pieces:
        ids = list(pc.points)
        rows, known, W = control_of(ids, ground)
        if len(rows) < 2:
            continue
        X = np.array([pc.points[ids[r]] for r in rows])
        fit = fit_similarity(X, known, W, robust="huber" if len(rows) >= 5 else "none")
        if fit.ok:
            pc.transform(fit.transform)
            out.append((len(rows), pc))
    return [pc for _, pc in sorted(out, key=lambda t: -t[0])]


def resect(xy_mm, X_m, f_mm, *, max_iter: int = 30):
    """Space resection of one photo from ground points.

    Parameters
    ----------
    xy_mm : ndarray, shape (n, 2)
        Image coordinates reduced to the principal point, mm.
    X_m : ndarray, shape (n, 3)
        Ground coordinates, metres.
    f_mm : float

    Returns
    -------
    R : ndarray, shape (3, 3)
        Photo-to-ground rotation.
    C : ndarray, shape (3,)
        Projection centre, metres.
    rms_mm : float
        Robust RMS of the image residuals, mm (NaN when the resection failed).
    """
    xy = np.asarray(xy_mm, float)
    X = np.asarray(X_m, float)
    start = _resection_start(xy, X, f_mm)
    if start is None:
        return np.eye(3), np.zeros(3), float("nan")
    R, C = start
    scale = np.nan
    for _ in range(max_iter):
        v = (xy - project_mm(R, C, X, f_mm)).ravel()
        # the update R @ rotvec(dx[:3]) turns the photo about its own axes
        J = jacobian_pose(R, C, X, f_mm, rotation="photo").reshape(-1, 6)
        e = np.hypot(v[0::2], v[1::2])
        scale = robust_scale(e, center=False) + 1e-9
        ww = np.repeat(huber_weight(e / scale, HUBER_K), 2)
        N = J.T @ (J * ww[:, None])
        try:
            dx = np.linalg.solve(N, J.T @ (ww * v))
        except np.linalg.LinAlgError:
            return R, C, float("nan")
        R, C = R @ rotvec_to_matrix(dx[:3]), C + dx[3:]
        if np.all(np.abs(dx[:3]) < 1e-9) and np.all(np.abs(dx[3:]) < 1e-6):
            break
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(C))):
        return np.eye(3), np.zeros(3), float("nan")
    return R, C, float(scale)


def _resection_start(xy, X, f_mm):
    """(R, C) of a near-vertical photo mapping its image to the ground plane by a 2-D
    similarity, or None when the image points coincide."""
    z = xy[:, 0] + 1j * xy[:, 1]
    Z = X[:, 0] + 1j * X[:, 1]
    zc, Zc = z - z.mean(), Z - Z.mean()
    a = np.vdot(zc, Zc) / max(np.vdot(zc, zc).real, 1e-30)
    m, kappa = abs(a), float(np.angle(a))
    if not np.isfinite(m) or m <= 0:
        return None
    nadir = Z.mean() - a * z.mean()
    return (opk_to_matrix(0.0, 0.0, kappa),
            np.array([nadir.real, nadir.imag, X[:, 2].mean() + m * f_mm]))


@dataclass(frozen=True, eq=False)
class _Observations:
    """The image observations of a block as :func:`grow_block` reads them: photo and
    point index per row (n,), reduced coordinates (n, 2) mm, camera constant (n,) mm."""

    img: object
    photo_of: np.ndarray
    point_of: np.ndarray
    xy: np.ndarray
    f_obs: np.ndarray

    @classmethod
    def of(cls, block) -> _Observations:
        img = block.image
        photo_of = np.asarray(img.photo_idx)
        f = np.array([block.camera_of(p).f_mm if p in block.photo_camera else np.nan
                      for p in img.photo_ids])
        return cls(img, photo_of, np.asarray(img.point_idx), block.image_xy_reduced(),
                   f[photo_of])

    @property
    def n_pts(self) -> int:
        return len(self.img.point_ids)

    def rows_of(self, photo: str) -> np.ndarray:
        return np.flatnonzero(self.photo_of == self.img.photo_ids.index(photo))

    def intersect(self, poses) -> np.ndarray:
        """:func:`_intersect_known` of these observations, shape (n_pts, 3)."""
        return _intersect_known(poses, self.img, self.xy, self.f_obs, self.photo_of,
                                self.point_of, self.n_pts)


def grow_block(block, models: Sequence[StereoModel] = (), *,
               seeds: Sequence[Network] = ()) -> GrownBlock:
    """Start values of every photo reachable through ties and control.

    Parameters
    ----------
    block : aerotri.block.Block
        In the frame of the adjustment (local Cartesian).
    models : sequence of StereoModel
        The models that solved (their points the RO kept).
    seeds : sequence of Network
        Pieces already on the ground (e.g. strips chaining oriented); their photos keep
        their poses.

    Raises
    ------
    DegenerateGeometryError
        Naming the photos that get no start value and the known points each sees.
    """
    obs = _Observations.of(block)
    poses, how = _given_poses(block, seeds)
    loose: list[_Piece] = []
    if len(poses) < len(block.photos):
        loose = _place_pieces(block, models, poses, how)
    pts = _grow(block, obs, poses, how, _full_control(block), loose)
    missing = [p for p in block.photos if p not in poses]
    if missing:
        raise _no_start_value(block, obs, missing, pts)
    X_all = obs.intersect(poses)
    keep = [i for i in range(obs.n_pts) if np.all(np.isfinite(X_all[i]))]
    warnings: list[Diagnostic] = []
    lost = obs.n_pts - len(keep)
    if lost:
        warnings.append(warning(
            "grow.points_left_out", f"{lost} measured point(s) are seen from fewer than two "
            "photos with start values (or rays too close) and are left out",
            points=[obs.img.point_ids[i] for i in range(obs.n_pts)
                    if not np.all(np.isfinite(X_all[i]))],
            figures={"n_points": lost}))
    photos = tuple(block.photos)
    net = Network(photos, np.array([poses[p][0] for p in photos]),
                  np.array([poses[p][1] for p in photos]),
                  tuple(obs.img.point_ids[i] for i in keep), X_all[keep], frame="ground")
    return GrownBlock(net, how, tuple(warnings))


def _given_poses(block, seeds):
    """Poses (id -> (R, C)) and their origin from the seeds, then from ``exterior.csv``."""
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    how: dict[str, Placement] = {}
    for net in seeds:
        for p, R, C in zip(net.photo_ids, net.R_photo_to_frame, net.C_m):
            poses.setdefault(p, (R, C))
            how.setdefault(p, PIECE)
    ext = block.exterior
    if ext is not None:
        Rx = opk_to_matrix(ext.opk_rad[:, 0], ext.opk_rad[:, 1], ext.opk_rad[:, 2])
        for p, R, C in zip(ext.photo_ids, Rx.reshape(-1, 3, 3), ext.XYZ_m):
            if p in block.photo_camera and p not in poses:
                poses[p], how[p] = (R, C), EXTERIOR
    return poses, how


def _full_control(block) -> dict[str, np.ndarray]:
    """Ground coordinates (3,) of the control points known in all three axes."""
    known: dict[str, np.ndarray] = {}
    if block.ground is not None:
        g = block.ground
        full = g.used_mask().all(axis=1)
        for i, p in enumerate(g.ids):
            if full[i] and g.roles[i] in ("control",):
                known[p] = g.XYZ_m[i]
    return known


def _place_pieces(block, models, poses, how) -> list[_Piece]:
    """Merge the chained pieces, put those with control on the ground (their photos get
    poses) and return the others (``loose``)."""
    merged = _merge_pieces(_strip_pieces(models))
    grounded = _ground_pieces(merged, block.ground)
    for pc in grounded:
        for p, pose in pc.photos.items():
            if p not in poses:
                poses[p], how[p] = pose, PIECE
    return [pc for pc in merged if all(pc is not g for g in grounded)]


def _grow(block, obs: _Observations, poses, how, known, loose) -> dict[str, np.ndarray]:
    """Step 3 of the module docstring: intersect, attach loose pieces, resect, until no
    photo is added.  Fills ``poses`` and ``how``; returns the points with ground
    coordinates (id -> X (3,))."""
    point_ids = obs.img.point_ids
    strict = True
    while True:
        X_all = obs.intersect(poses)
        pts = {point_ids[i]: X_all[i] for i in range(obs.n_pts)
               if np.all(np.isfinite(X_all[i]))}
        pts.update({p: x for p, x in known.items() if p not in pts})
        if loose and _attach_pieces(loose, poses, how, pts):
            continue                     # new photos: intersect again first
        todo = _resection_candidates(block, obs, poses, pts)
        if not todo:
            return pts
        if not _resect_photos(obs, todo, poses, how, pts, strict):
            if not strict:
                if _interpolate_in_strips(block, poses, how, {p for _, p, _ in todo}):
                    continue
                return pts
            strict = False


def _resection_candidates(block, obs: _Observations, poses, pts):
    """(number, photo, rows) of every photo without a pose that sees at least
    :data:`MIN_RESECTION` points with ground coordinates."""
    point_ids = obs.img.point_ids
    todo = []
    for p in block.photos:
        if p in poses or p not in obs.img.photo_ids:
            continue
        have = [r for r in obs.rows_of(p) if point_ids[obs.point_of[r]] in pts]
        if len(have) >= MIN_RESECTION:
            todo.append((len(have), p, have))
    return todo


def _resect_photos(obs: _Observations, todo, poses, how, pts, strict: bool) -> bool:
    """Resect the candidates, most points first; take those that fit (``strict``) or are
    plausible.  Returns whether any photo got a pose."""
    point_ids = obs.img.point_ids
    added = False
    H = _median_height(poses, pts, obs.img, obs.photo_of, obs.point_of)
    for n, p, rows in sorted(todo, key=lambda t: -t[0]):
        X = np.array([pts[point_ids[obs.point_of[r]]] for r in rows])
        R, C, rms = resect(obs.xy[rows], X, float(obs.f_obs[rows[0]]))
        # a resection on blundered points fits badly; a diverged one lands far away:
        # either would seed wrong points
        if np.isfinite(rms) and (rms <= RESECTION_MAX_RMS_MM if strict
                                 else _plausible(C, X, H)):
            poses[p], how[p] = (R, C), Placement(StartFrom.RESECTION, n)
            added = True
    return added


def _no_start_value(block, obs: _Observations, missing, pts) -> DegenerateGeometryError:
    """The error naming the photos without a start value, strip by strip, with the number
    of their points that have ground coordinates."""
    point_ids = obs.img.point_ids
    parts = []
    for st in block.strips:
        here = []
        for p in st.photos:
            if p not in missing:
                continue
            n = 0
            if p in obs.img.photo_ids:
                n = sum(point_ids[obs.point_of[r]] in pts for r in obs.rows_of(p))
            here.append(f"{p} ({n})")
        if here:
            parts.append(f"strip {st.id}: {', '.join(here)}")
    return DegenerateGeometryError(
        f"no start value for {len(missing)} photo(s), with the number of their points "
        f"that have ground coordinates: {'; '.join(parts)}. A photo needs "
        f"{MIN_RESECTION} measured points that are control or seen from two oriented "
        "photos, or a model tied to the oriented block: add control there or measure "
        "tie points to the neighbouring photos and strips", code="grow.no_start_value",
        photos=missing)


def _attach_pieces(loose: list, poses, how, pts) -> bool:
    """Put pieces without control of their own on the ground through their points that
    have ground coordinates and their photos already oriented (centres), a similarity
    each (Huber with five or more); attached pieces leave ``loose``.  Returns whether a
    photo got a start value."""
    added = False
    for pc in list(loose):
        ids = [p for p in pc.points if p in pts]
        phs = [p for p in pc.photos if p in poses]
        if len(ids) + len(phs) < MIN_COMMON:
            continue
        src = np.array([pc.points[p] for p in ids] + [pc.photos[p][1] for p in phs])
        dst = np.array([pts[p] for p in ids] + [poses[p][1] for p in phs])
        fit = fit_similarity(src, dst, robust="huber" if len(src) >= 5 else "none")
        if not fit.ok:
            continue
        pc.transform(fit.transform)
        loose.remove(pc)
        for p, pose in pc.photos.items():
            if p not in poses:
                poses[p], how[p] = pose, PIECE
                added = True
    return added


def _interpolate_in_strips(block, poses, how, candidates) -> bool:
    """Start values of ``candidates`` (photos whose resection never fitted) between their
    oriented neighbours in the strip: the mean centre and the rotation of the previous
    photo; the bundle takes it from there.  Returns whether any photo got one."""
    added = False
    for st in block.strips:
        ph = list(st.photos)
        for k, p in enumerate(ph):
            if p not in candidates or p in poses:
                continue
            nb = [ph[j] for j in (k - 1, k + 1) if 0 <= j < len(ph) and ph[j] in poses]
            if len(nb) < 2:
                continue
            C = np.mean([poses[q][1] for q in nb], axis=0)
            poses[p], how[p] = (poses[nb[0]][0], C), NEIGHBOURS
            added = True
    return added


def _median_height(poses, pts, img, photo_of, point_of) -> float:
    """Median height (m) of the oriented photos above the known points they see."""
    z = np.full(len(img.point_ids), np.nan)
    for i, p in enumerate(img.point_ids):
        if p in pts:
            z[i] = pts[p][2]
    ori = np.array([poses[p][1][2] if p in poses else np.nan for p in img.photo_ids])
    h = ori[photo_of] - z[point_of]
    h = h[np.isfinite(h)]
    return float(np.median(h)) if h.size else float("nan")


def _plausible(C, X, H) -> bool:
    """A resected centre C (3,) over its points X (n, 3) at about the block's height H."""
    if not np.isfinite(H) or H <= 0:
        return True
    dz = C[2] - np.mean(X[:, 2])
    plan = np.linalg.norm(C[:2] - X[:, :2].mean(axis=0))
    return bool(abs(dz - H) <= HEIGHT_TOLERANCE * H and plan <= 2.0 * H)


def _intersect_known(poses, img, xy, f_obs, photo_of, point_of, n_pts):
    """Every point intersected from the oriented photos' rays (NaN where it cannot be)."""
    ori = np.array([p in poses for p in img.photo_ids])
    rows = np.flatnonzero(ori[photo_of])
    if not len(rows):
        return np.full((n_pts, 3), np.nan)
    R = np.array([poses[p][0] if p in poses else np.eye(3) for p in img.photo_ids])
    C = np.array([poses[p][1] if p in poses else np.zeros(3) for p in img.photo_ids])
    ph = photo_of[rows]
    return intersect_rays(R[ph], C[ph], xy[rows], f_obs[rows], point_of[rows], n_pts,
                          min_eigenvalue=MIN_EIGENVALUE)
