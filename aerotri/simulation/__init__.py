"""Seeded synthetic blocks with truth, image noise, blunders and systematic image errors.

A simulated block is flown over a smooth random terrain in ``n_strips`` parallel strips
along the ground X axis (easting), strip 1 in the south.  Strips are flown alternately
east and west (kappa near 0 and near pi) unless ``alternate`` is off.  Photo ``j`` of a
strip (physical order, west to east) has its nominal projection centre at
``X0 + j * B``, the strip ``s`` at ``Y0 + s * A``, at the height ``Z_terrain + H``, with the
base ``B = (1 - forward_overlap) * format_x * H / f`` and the strip spacing
``A = (1 - side_overlap) * format_y * H / f``.

Points sit in the standard (von Gruber) positions of every model: columns at the nadir
points of the two photos (fractions 0 and 1 of the base) and in between (1/2 for 9
points; 1/3 and 2/3 for 12 and 16), rows on the strip axis and at ``+-d`` with
``d = A / 2``, i.e. in the middle of the side overlap (16 points: rows at ``+-d`` and
``+-d/3``).  The nadir columns lie in the triple overlap and are shared by neighbouring
models (models chain through them); the rows at ``+-d`` are shared by neighbouring strips
(the tie points in the side overlap, measured on up to six photos).  Every point is
moved off its standard position by a uniform random offset of at most ``jitter_mm``
(image scale) and gets the terrain height there.

Image coordinates are the collinearity projection in the convention of
:mod:`aerotri.geometry.rotations`: the ray of (x, y) is (x, y, -f) in the photo frame and
``R = Rx(omega) Ry(phi) Rz(kappa)`` maps it to the ground, so with ``v = R^T (X - C)``,
``x = -f v_x / v_z`` and ``y = -f v_y / v_z``.  Then, in this order:

1. systematic errors: radial distortion ``x += x k1 r^2`` (``k1_per_mm2``), film
   deformation ``x' = (1 + film_affinity + e_x) x + (film_shear + e_s) y``,
   ``y' = (1 + e_y) y`` with per-photo random ``e`` of standard deviation ``film_sigma``;
2. only points inside the frame format (after step 1) are measured;
   a point is projected only into the photos whose centre lies within
   :func:`window_radius` of it horizontally (a bound from the frame, the systematic
   errors, the tilts, the flying height and the relief, so no measurable point is left
   out: the block is the all-pairs one bit for bit, in about linear time and memory);
3. Gaussian noise of ``sigma_mm`` on x and y;
4. blunders: ``round(blunder_rate * n)`` observations get a displacement of length
   ``blunder_mm`` in a random direction; every one is recorded.

Each ingredient draws from its own random stream (``numpy.random.SeedSequence(seed)``
spawned), so changing the noise does not move the photos, and a noise-free run with the
same seed has the same geometry and blunders as the noisy one.

A block in a real CRS (``crs`` and ``origin_lonlat_h``)
-----------------------------------------------------
Without ``crs`` the ground is a plane frame and nothing below applies.  With it, the same
flight plan (same random draws) is flown over the curved earth, simulated in the local
east-north-up frame :class:`aerotri.crs.LocalFrame` at ``origin_lonlat_h`` (longitude,
latitude on the CRS's datum, ellipsoidal height), where the 3D geometry is exact:

* the plan (point and photo positions, the same numbers as without a CRS) is centred on the
  origin (the middle of the nominal projection centres' extent goes to the origin) and
  turned so that the strips run along grid east at the origin (the CRS's X axis; true east
  for a geographic CRS), i.e. ``EN = Rz(gamma0)^T (XY - centre)`` with ``gamma0`` the
  meridian convergence at the origin;
* terrain heights and flying heights are heights in the CRS's Z (above the ellipsoid for a
  2D CRS): every ground point and projection centre is put at its local E, N with
  :meth:`LocalFrame.local_at_height`, so the ground 11 km from the origin lies 9.5 m below
  the frame's plane and each camera flies ``terrain_Z_m + H_m`` (+ its height deviation)
  above the ellipsoid;
* the drawn omega, phi, kappa are the attitude relative to the CRS's axes at the photo (grid
  east, grid north, ellipsoid normal: :meth:`LocalFrame.rotation_crs_to_local`), so the
  cameras tilt with the local vertical: ``R_local = rotation_crs_to_local(C) @ R``.

Image coordinates are projected in the local frame exactly as without a CRS.  The block's
ground points, exterior orientation and ``truth/`` are written in the CRS
(:meth:`LocalFrame.to_crs`, what :func:`aerotri.crs.georeference_truth` does); the angles
written are the drawn ones, which is what :meth:`LocalFrame.opk_to_crs` gives back from
the local rotations.  Partial control also gets the coordinates its role ignores (their
true values, as a map would give them roughly), so that ``localize`` converts it exactly.
``Simulation.frame`` and ``Simulation.truth_local`` hold the frame and the local truth.

:func:`simulate` is pure (no files); :func:`aerotri.io.truth.write_simulation` writes the
block and ``truth/``; :func:`aerotri.io.truth.load_truth` reads ``truth/`` back for tests and
studies.
"""

from aerotri.simulation.config import (
    CAMERA_SIGMA_FLOOR_MM,
    CONTROL_LAYOUTS,
    EXTERIOR_CHOICES,
    PRESETS,
    TIE_PATTERNS,
    SimulationConfig,
    SimulationError,
    config_as_dict,
    preset,
)
from aerotri.simulation.core import Simulation, simulate, truth_readme
from aerotri.simulation.geometry import photo_id, point_id, window_radius

__all__ = ["CAMERA_SIGMA_FLOOR_MM", "CONTROL_LAYOUTS", "EXTERIOR_CHOICES", "PRESETS",
           "TIE_PATTERNS", "Simulation", "SimulationConfig", "SimulationError",
           "config_as_dict", "photo_id", "point_id", "preset", "simulate", "truth_readme",
           "window_radius"]
