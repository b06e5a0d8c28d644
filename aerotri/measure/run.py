"""The stages of ``aerotri measure`` in order (each function under 60 lines).

photographs -> EXIF (camera, GNSS) -> projected flight and strips -> pairs from the
predicted footprints -> SIFT (pycolmap, on disk) -> matching and two-view verification of
those pairs -> consistent tracks -> tie points in the standard positions of every model
(plus the ties between strips) -> a FORMAT v2 block, read back before it is kept.
"""

from __future__ import annotations

import contextlib
import re
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from aerotri.diagnostics import Diagnostic, listed, note, warning
from aerotri.errors import AerotriError, OutputPathError
from aerotri.io.atomic import replace_problem
from aerotri.io.exif import PhotoExif, list_images, read_exif
from aerotri.io.measured import MeasuredBlock, MeasuredCamera, write_measured
from aerotri.measure import features
from aerotri.measure.axes import orient
from aerotri.measure.flight import project, strips_from_track
from aerotri.measure.gruber import LAYOUTS, layout_tracks, select_model, spread_tracks
from aerotri.measure.options import MeasureOptions, parse_points
from aerotri.measure.pairs import footprint_radius_m, plan_pairs
from aerotri.measure.tracks import Tracks, build_tracks


def _silent(stage, items):
    return contextlib.nullcontext(items)


@dataclass
class MeasureResult:
    """What was measured (the numbers also go to measure.json)."""

    out: Path
    photos: int
    pairs_planned: dict
    pairs_verified: int
    tracks: int
    tracks_inconsistent: int
    points: int
    observations: int
    models: int
    models_complete: dict
    components: int
    seconds: dict
    diagnostics: list = field(default_factory=list)


def camera_id(exif: PhotoExif) -> str:
    """A camera id from the EXIF make and model (``DJI_FC350``)."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", exif.camera).strip("_") or "camera"


def read_photos(folder, progress=_silent) -> tuple[list[Path], list[PhotoExif]]:
    files = list_images(folder)
    stems = {}
    for f in files:
        if f.stem in stems:
            raise AerotriError(f"{f}: photo id {f.stem!r} is also {stems[f.stem]}; give each "
                               "photograph its own name", code="measure.duplicate_photo",
                               photos=[f.stem])
        stems[f.stem] = f.name
    with progress("EXIF", files) as bar:
        exif = [read_exif(f) for f in bar]
    return files, exif


def cameras_of(exif: list[PhotoExif], opts: MeasureOptions, given: dict | None = None):
    """One :class:`MeasuredCamera` per EXIF camera; ``given`` (id -> dict with ``f``,
    ``pixel_size_mm``) wins over the EXIF."""
    given = given or {}
    cams = {}
    for e in exif:
        cid = camera_id(e)
        g = given.get(cid) or given.get("camera") or {}
        f = g.get("f", e.f_mm)
        p = g.get("pixel_size_mm", e.pixel_mm)
        if f is None or p is None:
            what = "focal length" if f is None else "pixel size (no focal plane resolution " \
                                                     "and no 35 mm equivalent)"
            raise AerotriError(f"{e.name}: the EXIF gives no {what}; give the camera in "
                               "--camera FILE ([camera] f = ..., pixel_size_mm = ...)",
                               code="measure.no_camera", photos=[e.photo_id])
        c = MeasuredCamera(cid, float(f), float(p), e.width_px, e.height_px, opts.sigma_px)
        if cams.setdefault(cid, c).width_px != c.width_px or cams[cid].height_px != c.height_px:
            raise AerotriError(f"{e.name}: {e.width_px} x {e.height_px} px, other photos of "
                               f"camera {cid} are {cams[cid].width_px} x {cams[cid].height_px}",
                               code="measure.mixed_sizes", photos=[e.photo_id])
    return cams


def flight_of(exif: list[PhotoExif], opts: MeasureOptions, strips_given=None):
    """Projected GNSS positions and the strips (photo indices), with diagnostics."""
    diags: list[Diagnostic] = []
    has = np.array([e.has_gps for e in exif])
    if not has.any():
        raise AerotriError("no photograph has EXIF GPS: give the strips and the camera in "
                           "--camera FILE ([[strips]] photos = [...])", code="measure.no_gps")
    if not has.all():
        miss = [e.photo_id for e, h in zip(exif, has) if not h]
        diags.append(warning("measure.no_gps", f"{len(miss)} photo(s) without EXIF GPS "
                             f"({listed(miss, 5)}): placed at the block's median for "
                             "pair planning, adjusted without GNSS", photos=miss))
    lon = np.array([e.lon_deg if e.has_gps else np.nan for e in exif], float)
    lat = np.array([e.lat_deg if e.has_gps else np.nan for e in exif], float)
    alt = np.array([e.alt_m if e.alt_m is not None else np.nan for e in exif], float)
    fl = project(np.where(has, lon, np.nanmedian(lon)), np.where(has, lat, np.nanmedian(lat)),
                 np.where(np.isfinite(alt), alt, np.nanmedian(alt)))
    xyz = np.where(has[:, None] & np.isfinite(alt)[:, None], fl.xyz_m, np.nan)
    if strips_given is not None:
        return fl.crs, fl.xyz_m, xyz, strips_given, diags
    strips = []
    for cam in sorted({camera_id(e) for e in exif}):
        idx = [i for i, e in enumerate(exif) if camera_id(e) == cam]
        idx.sort(key=lambda i: (exif[i].time_s if exif[i].time_s is not None else 0.0,
                                exif[i].name))
        strips += strips_from_track(fl.xyz_m[:, :2], idx, turn_deg=opts.turn_deg)
    return fl.crs, fl.xyz_m, xyz, strips, diags


def match_block(files, pairs, opts: MeasureOptions, workdir: Path, progress=_silent):
    """SIFT, matching and verification by pycolmap, in chunks (one progress step each)."""
    features.require_pycolmap()
    names = [f.name for f in files]
    db = workdir / "database.db"
    chunk = 4
    with progress("SIFT features", range(0, len(names), chunk)) as bar:
        for k in bar:
            features.extract(db, files[0].parent, names[k:k + chunk], opts.sift)
    step = 16
    with progress("matching", range(0, len(pairs), step)) as bar:
        for k in bar:
            features.match(db, names, pairs[k:k + step], opts.sift, workdir)
    return features.read_features(db, names, pairs)


def choose_points(tracks: Tracks, strips, pair_plan, matches, sizes, opts: MeasureOptions):
    """The tracks to keep and the per-model standard-position records."""
    mode, n = parse_points(opts.points)
    rays = tracks.rays
    models = [select_model(tracks, rays, a, b, sizes[a]) for s in strips
              for a, b in zip(s[:-1], s[1:])]
    keep = []
    for m in models:
        if mode == "gruber":
            keep.append(layout_tracks(m, n))
        elif mode == "per_model":
            keep.append(spread_tracks(tracks, rays, m.left, m.right, sizes[m.left], n))
    for (a, b), kind in zip(map(tuple, pair_plan.pairs), pair_plan.kind):
        if kind == "cross" and (a, b) in matches:
            keep.append(spread_tracks(tracks, rays, a, b, sizes[a], opts.cross_points))
    if mode == "all":
        keep = [np.arange(tracks.n_tracks)]
    chosen = np.unique(np.concatenate(keep)) if keep else np.zeros(0, int)
    return tracks.subset(chosen), models


def components(tracks: Tracks, n_photos: int, min_shared: int = 3) -> np.ndarray:
    """Connected groups of photos (sharing at least ``min_shared`` points): labels."""
    t, p = tracks.track, tracks.photo
    inc = coo_matrix((np.ones(len(t)), (p, t)), shape=(n_photos, max(tracks.n_tracks, 1)))
    shared = (inc @ inc.T).tocoo()
    ok = (shared.data >= min_shared) & (shared.row != shared.col)
    g = coo_matrix((np.ones(ok.sum()), (shared.row[ok], shared.col[ok])),
                   shape=(n_photos, n_photos))
    return connected_components(g, directed=False)[1]


def model_diagnostics(models, ids, strip_ids) -> list[Diagnostic]:
    weak = [m for m in models if m.filled[6] < 6]
    if not weak:
        return []
    names = [f"{ids[m.left]}-{ids[m.right]}" for m in weak]
    return [warning("measure.weak_model", f"{len(weak)} of {len(models)} models have fewer "
                    f"than the 6 von Gruber points ({listed(names, 6)}) (likely cause: too little "
                    "texture or overlap there; more features (--max-features) or a lower "
                    "--first-octave may find them)", models=names,
                    figures={"weak_models": len(weak)})]


def measure(images, out, opts: MeasureOptions | None = None, workdir=None, given=None,
            progress=_silent) -> MeasureResult:
    """Measure the photographs in ``images`` and write the block ``out`` (module docstring).

    ``given`` is an optional dict from a camera file: ``cameras`` (id -> keys) and
    ``strips`` (list of lists of photo ids).
    """
    opts = opts or MeasureOptions()
    parse_points(opts.points)
    problem = replace_problem(Path(out).resolve(), "measure")
    if problem:  # before any work, not after the matching
        raise OutputPathError(f"{out}: {problem}")
    given = given or {}
    t = {"start": time.perf_counter()}
    files, exif = read_photos(images, progress)
    ids = [e.photo_id for e in exif]
    cams = cameras_of(exif, opts, given.get("cameras"))
    strips_given = _given_strips(given.get("strips"), ids)
    crs, xyz_plan, gnss, strips, diags = flight_of(exif, opts, strips_given)
    cam_of = [cams[camera_id(e)] for e in exif]
    radius = footprint_radius_m([c.width_px for c in cam_of], [c.height_px for c in cam_of],
                                [c.pixel_mm for c in cam_of], [c.f_mm for c in cam_of],
                                xyz_plan[:, 2] - opts.ground_height_m)
    plan = plan_pairs(xyz_plan[:, :2], radius, strips, opts.neighbours, opts.min_overlap)
    t["flight"] = time.perf_counter()
    with _workdir(workdir) as wd:
        kp, matches, configs = match_block(files, plan.pairs, opts, Path(wd), progress)
    t["matching"] = time.perf_counter()
    tracks = build_tracks(kp, matches)
    tracks, strips, turned = orient(tracks, strips, [c.id for c in cam_of],
                                    [c.height_px for c in cam_of])
    cams = {k: (replace(c, width_px=c.height_px, height_px=c.width_px) if k in turned else c)
            for k, c in cams.items()}
    cam_of = [cams[c.id] for c in cam_of]
    sizes = [(c.width_px, c.height_px) for c in cam_of]
    chosen, models = choose_points(tracks, strips, plan, matches, sizes, opts)
    t["tracks"] = time.perf_counter()
    if turned:
        diags.append(note("measure.turned", f"camera(s) {', '.join(sorted(turned))} "
                          "turned by 90 degrees: their strips overlap along image rows, and "
                          "x must run along the flight; measurements are (H - row, column) "
                          "of the turned H x W frame", figures={"cameras": len(turned)}))
    t["verified_by"] = dict(Counter(configs.values()))
    return _finish(out, opts, exif, ids, cams, cam_of, crs, gnss, strips, plan, matches,
                   tracks, chosen, models, diags, t, turned)


def _given_strips(strips, ids):
    if not strips:
        return None
    pos = {p: i for i, p in enumerate(ids)}
    unknown = [p for s in strips for p in s if p not in pos]
    if unknown:
        raise AerotriError(f"the strips of the camera file name photos that are not in the "
                           f"folder: {listed(unknown, 5)}", code="measure.unknown_photo",
                           photos=unknown)
    in_strips = {p for s in strips for p in s}
    rest = [[pos[p]] for p in ids if p not in in_strips]
    return [[pos[p] for p in s] for s in strips] + rest


@contextlib.contextmanager
def _workdir(workdir):
    if workdir is not None:
        Path(workdir).mkdir(parents=True, exist_ok=True)
        yield Path(workdir)
    else:
        with tempfile.TemporaryDirectory(prefix="aerotri-measure-") as d:
            yield Path(d)


def _finish(out, opts, exif, ids, cams, cam_of, crs, gnss, strips, plan, matches, tracks,
            chosen, models, diags, t, turned) -> MeasureResult:
    labels = components(chosen, len(ids))
    n_comp = int(labels.max()) + 1 if len(labels) else 0
    diags = diags + model_diagnostics(models, ids, None)
    if n_comp > 1:
        sizes = np.bincount(labels)
        diags.append(warning("measure.disconnected", f"the photos fall into {n_comp} groups "
                             f"not tied by 3 common points (sizes {sorted(sizes.tolist())[::-1]}"
                             "); aerotri block adjusts the largest only if told so",
                             figures={"components": n_comp}))
    if tracks.n_inconsistent:
        diags.append(note("measure.inconsistent_tracks", f"{tracks.n_inconsistent} tracks "
                          "through two points of one photo dropped",
                          figures={"tracks": tracks.n_inconsistent}))
    complete = {str(k): sum(m.complete(k) for m in models) for k in LAYOUTS}
    strip_list = [(str(k + 1), [ids[i] for i in s]) for k, s in enumerate(strips)]
    sig = np.array([[e.sigma_xy_m, e.sigma_xy_m, e.sigma_z_m] for e in exif])
    times = np.array([e.time_s if e.time_s is not None else np.nan for e in exif])
    secs = {"flight": t["flight"] - t["start"], "matching": t["matching"] - t["flight"],
            "tracks": t["tracks"] - t["matching"]}
    summary = {"photos": len(ids), "points_option": opts.points,
               "turned_cameras": sorted(turned),
               "pairs_planned": {k: plan.count(k) for k in ("model", "triple", "cross")},
               "pairs_verified": len(matches), "pairs_verified_by": t["verified_by"],
               "tracks": tracks.n_tracks,
               "tracks_inconsistent": tracks.n_inconsistent, "points": chosen.n_tracks,
               "observations": len(chosen.track), "models": len(models),
               "models_complete": complete, "components": n_comp, "seconds": secs,
               "models_detail": [{"left": ids[m.left], "right": ids[m.right],
                                  "common_tracks": m.common,
                                  "filled": {str(k): v for k, v in m.filled.items()}}
                                 for m in models],
               "warnings": [d.as_dict() for d in diags]}
    mb = MeasuredBlock(
        name=Path(out).name, description=f"measured by aerotri measure from {len(ids)} "
        "photographs (SIFT, matching and verification by pycolmap)"
        + (f"; camera(s) {', '.join(sorted(turned))} turned by 90 degrees (col, row = "
           "H - row, column of the photograph)" if turned else ""),
        cameras=tuple(cams.values()), photos=ids, photo_camera=[c.id for c in cam_of],
        strips=strip_list, obs_photo=chosen.photo,
        obs_point=np.array([f"t{k + 1}" for k in chosen.track], dtype=object),
        obs_xy_px=chosen.xy_px, crs=crs, gnss_xyz_m=gnss, gnss_sigma_m=sig, time_s=times,
        summary=summary)
    write_measured(mb, out)
    return MeasureResult(Path(out), len(ids), summary["pairs_planned"], len(matches),
                         tracks.n_tracks, tracks.n_inconsistent, chosen.n_tracks,
                         len(chosen.track), len(models), complete, n_comp, secs, diags)
