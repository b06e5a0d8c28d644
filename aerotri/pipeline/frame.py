"""A whole block moved into the local topocentric frame of its ground CRS, and back.

The geodesy (the frame, its exact transformations and their error budget) is
:mod:`aerotri.crs`; this module knows the :class:`aerotri.block.Block` and is called by the
pipeline only, before any computation: every stage then works in local ENU metres.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from aerotri.block import Exterior, GroundPoints
from aerotri.crs import LocalFrame, resolve_crs
from aerotri.diagnostics import warning

__all__ = ["block_origin", "localize"]


def block_origin(block):
    """Centre of a block in CRS coordinates, shape (3,): the middle of the extent of the
    ground points' X, Y (projection centres when no ground point has X, Y) and the mean of
    their known Z (0 when none).  None when the block has no ground coordinates."""
    xy, z = np.zeros((0, 2)), np.zeros(0)
    if block.ground is not None and len(block.ground):
        used = block.ground.used_mask()
        g = block.ground.XYZ_m
        xy = g[used[:, 0] & used[:, 1], :2]
        z = g[used[:, 2], 2]
    if len(xy) == 0 and block.exterior is not None and len(block.exterior.photo_ids):
        xy = block.exterior.XYZ_m[:, :2]
    if len(xy) == 0 and block.navigation is not None:
        xy = block.navigation.gnss.XYZ_m[:, :2]
    if len(xy) == 0:
        return None
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    return np.array([centre[0], centre[1], float(np.mean(z)) if len(z) else 0.0])


def localize(block, crs_override=None, origin=None, approx=None):
    """The block in the local topocentric frame, and the frame to go back.

    Parameters
    ----------
    block : aerotri.block.Block
    crs_override : str or pyproj.CRS, optional
        ``--crs``: replaces ``block.crs``.
    origin : array_like, shape (3,), optional
        Frame origin in CRS coordinates (default :func:`block_origin`).
    approx : mapping of str to array_like (3,), optional
        Approximate local ENU coordinates of points (e.g. a first adjustment's, in the
        frame returned by a previous call with the same origin): they fill the unknown
        coordinates of horizontal-only and vertical-only control, which makes their
        conversion exact (see the module's NaN rule).  Without it a coordinate ignored by
        the role is filled from the file when it has a value there, else from the origin.

    Returns
    -------
    local_block : Block
        ``crs=None``; ground points and exterior positions in ENU metres, exterior angles
        in the local axes; coordinates a role ignores are NaN; sigmas unchanged (metres;
        the frames differ by a rotation and a scale below 1e-3).  ``warnings`` gains a line
        when partial control was converted with the origin's values.
    frame : LocalFrame
        ``frame.to_crs(XYZ_local)`` and ``frame.differences(...)`` take results back.
    """
    user = crs_override if crs_override is not None else block.crs
    crs = resolve_crs(user)
    if crs is None:
        return block, LocalFrame.identity()
    o = block_origin(block) if origin is None else np.asarray(origin, float)
    if o is None:
        # nothing in the block is in the CRS (relative orientation only)
        return dataclasses.replace(block, crs=None), LocalFrame.identity()
    frame = LocalFrame.at(crs, o)
    changes = {"crs": None}
    notes = list(block.warnings)
    gp = block.ground
    if gp is not None and len(gp):
        changes["ground"], partial = _localize_ground(gp, frame, approx)
        notes += partial
    ex = block.exterior
    if ex is not None and len(ex.photo_ids):
        changes["exterior"] = Exterior(ex.photo_ids, frame.to_local(ex.XYZ_m),
                                       frame.opk_to_local(ex.opk_rad, ex.XYZ_m), ex.line)
    if block.navigation is not None:
        changes["navigation"] = _localize_navigation(block.navigation, frame)
    changes["warnings"] = tuple(notes)
    return dataclasses.replace(block, **changes), frame


def _localize_ground(gp, frame, approx):
    """Ground points in the local frame, and the notes on partial control converted with
    the origin's values (see :func:`localize`)."""
    notes = []
    used = gp.used_mask()
    # the file's values of coordinates a role ignores serve as approximations
    raw = np.where(np.isnan(gp.XYZ_m), gp.approx_m, gp.XYZ_m)
    known = np.where(used, raw, np.nan)
    fill = np.where(np.isfinite(raw), raw, frame.origin_crs)
    have_approx = np.zeros(len(gp), bool)
    if approx:
        rows = [i for i, p in enumerate(gp.ids) if p in approx]
        if rows:
            app = frame.to_crs(np.array([approx[gp.ids[i]] for i in rows], float))
            fill[rows] = np.where(np.isfinite(app), app, fill[rows])
            have_approx[rows] = True
    local = frame.to_local(known, fill=fill)
    v_only = ~used[:, 0] & used[:, 2] & ~have_approx & ~np.all(np.isfinite(raw[:, :2]), 1)
    h_only = used[:, 0] & ~used[:, 2] & ~have_approx & ~np.isfinite(raw[:, 2])
    if np.any(v_only):
        notes.append(warning(
            "frame.vertical_only_control",
            f"{int(v_only.sum())} vertical-only control point(s) converted to the "
                     "local frame at the block centre's X, Y: their heights are off by "
                     "the curvature drop d^2/2R (7.8 m at 10 km from the centre); "
                     "re-run localize with approx= from a first adjustment",
            points=[gp.ids[i] for i in np.flatnonzero(v_only)]))
    if np.any(h_only):
        notes.append(warning(
            "frame.horizontal_only_control",
            f"{int(h_only.sum())} horizontal-only control point(s) converted at "
                     f"the mean control height {frame.origin_crs[2]:.1f} m: their E, N "
                     "are off by |h - mean| d/R (0.16 m per 100 m at 10 km); re-run "
                     "localize with approx= from a first adjustment",
            points=[gp.ids[i] for i in np.flatnonzero(h_only)]))
    return GroundPoints(gp.ids, gp.roles, local, gp.sigma_m, gp.line), notes


def _localize_navigation(nav, frame):
    """GNSS antenna positions through the same transformation as the control; IMU
    attitudes turned into the local axes at each photo's antenna (the lever arm and the
    boresight are in the camera frame and stay as they are)."""
    g = nav.gnss
    gnss = dataclasses.replace(g, XYZ_m=frame.to_local(g.XYZ_m))
    imu = nav.imu
    if imu is not None:
        at = np.array([g.XYZ_m[g.get(p)] if g.get(p) is not None else frame.origin_crs
                       for p in imu.photo_ids]).reshape(-1, 3)
        imu = dataclasses.replace(imu, opk_rad=frame.opk_to_local(imu.opk_rad, at))
    return dataclasses.replace(nav, gnss=gnss, imu=imu)
