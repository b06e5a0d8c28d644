"""Strip formation by successive connection of models.

Every model of a strip comes in its own frame (origin at its left projection centre, x
along the base, z up, base length 1).  The first model fixes the strip frame; each next
model ``k`` is brought into it by a 7-parameter spatial similarity estimated from

* the points common to models ``k-1`` and ``k`` (the triple-overlap zone: seen on the
  three photos of the two models), and
* the shared projection centre (the right photo of model ``k-1`` is the left photo of
  model ``k``), which is exact in both model frames (it is fixed by the definition of
  each model frame, not intersected), hence given a large weight.

The scale of model ``k`` relative to ``k-1`` is thus transferred through the distances
of the triple-overlap points from the shared centre.  The similarity is estimated with
Huber reweighting when there are enough points to tell a bad one; the residuals of each
connection are reported.

A point's strip coordinates are the mean over the models it was used in; a photo's
projection centre and rotation the mean over its (one or two) models.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aerotri.diagnostics import Diagnostic, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.similarity import Similarity, fit_similarity_batch
from aerotri.model import StereoModel, form_models
from aerotri.network import Network
from aerotri.relative.block import BlockRO

PC_WEIGHT = 100.0
"""Weight of the shared projection centre relative to a triple-overlap point: the centre
is exact in both model frames, the points carry intersection errors."""


@dataclass(frozen=True, eq=False)
class Connection:
    """How model ``index`` was connected to model ``index - 1``.

    Attributes
    ----------
    index : int
    left, right : str
        Photos of the connected model.
    points : tuple of str
        Common points used.
    residuals : ndarray, shape (k, 3)
        Similarity residuals of the common points, strip units.
    rms : float
        RMS of those residuals (all axes), strip units.
    scale : float
        Scale factor model -> strip.
    downweighted : tuple of str
        Points the robust estimation gave a weight below 0.5.
    """

    index: int
    left: str
    right: str
    points: tuple[str, ...]
    residuals: np.ndarray
    rms: float
    scale: float
    downweighted: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class StripNetwork:
    """A strip in its own frame (the frame of its first model).

    Attributes
    ----------
    strip : str
    network : Network
        Photos and points in the strip frame (``frame="strip"``).
    models : tuple of StereoModel
    connections : tuple of Connection
        One per model after the first.
    transforms : tuple of Similarity
        Model frame -> strip frame, one per model.
    warnings : tuple of aerotri.diagnostics.Diagnostic
        Connections whose residuals stand out (:func:`_connection_warnings`).
    """

    strip: str
    network: Network
    models: tuple[StereoModel, ...]
    connections: tuple[Connection, ...]
    transforms: tuple[Similarity, ...]
    warnings: tuple[Diagnostic, ...] = ()

    def __repr__(self) -> str:
        return (f"StripNetwork(strip={self.strip!r}, {len(self.models)} models, "
                f"{len(self.network.point_ids)} points, {len(self.warnings)} warnings)")

    @property
    def rejected(self) -> tuple[tuple[int, str], ...]:
        """(model index, point id) of every point rejected in relative orientation."""
        return tuple((m.index, p) for m in self.models for p in m.rejected)


def connect_models(strip_id: str, models, *, min_common: int = 2,
                   pc_weight: float = PC_WEIGHT) -> StripNetwork:
    """Chain the models of a strip into the frame of its first model.

    Parameters
    ----------
    strip_id : str
    models : sequence of StereoModel
        In flight order; model ``k``'s left photo must be model ``k-1``'s right photo.
    min_common : int
        Fewest triple-overlap points (besides the shared projection centre) a connection
        may use.
    pc_weight : float
        Weight of the shared projection centre relative to a point.

    Returns
    -------
    StripNetwork

    Raises
    ------
    DegenerateGeometryError
        Naming the strip and the two models when they share too few points or the
        connection is undetermined.
    """
    out = connect_strips([(strip_id, models)], min_common=min_common, pc_weight=pc_weight)[0]
    if isinstance(out, Exception):
        raise out
    return out


def connect_strips(strips, *, min_common: int = 2, pc_weight: float = PC_WEIGHT) -> list:
    """:func:`connect_models` of several strips, every connection of every strip fitted
    in one :func:`aerotri.geometry.similarity.fit_similarity_batch` call.

    strips : sequence of (strip_id, models).  Returns, per strip, its StripNetwork or the
    DegenerateGeometryError that :func:`connect_models` would raise for it.
    """
    # every connection is fitted in the frames of its own two models (model k onto model
    # k-1), all at once, then chained: T_k = T_(k-1) o S_k.  This is the fit of model k
    # onto model k-1 already in the strip frame, since a similarity of the target scales
    # every weighted residual alike (same minimum, same robust weights)
    jobs, problems = [], []
    for strip_id, models in strips:
        models = list(models)
        first_error = None
        if not models:
            first_error = (0, DegenerateGeometryError(f"strip {strip_id}: no models",
                                                      code="chaining.no_models",
                                                      strips=[strip_id]))
        mine = []
        for k in range(1, len(models)):
            a, b = models[k - 1], models[k]
            if a.right != b.left:
                first_error = first_error or (k, DegenerateGeometryError(
                    f"strip {strip_id}: {a.label} and {b.label} do not share a photo",
                    code="chaining.models_disjoint", strips=[strip_id]))
                continue
            pos_a = {p: i for i, p in enumerate(a.point_ids)}
            pos_b = {p: i for i, p in enumerate(b.point_ids)}
            common = [p for p in a.point_ids if p in pos_b]
            if len(common) < min_common:
                first_error = first_error or (k, DegenerateGeometryError(
                    f"strip {strip_id}: {a.label} and {b.label} share {len(common)} usable "
                    f"point(s) in the triple overlap (need {min_common} besides the "
                    f"projection centre of photo {b.left}); measure more points on photos "
                    f"{a.left}, {a.right} and {b.right}", code="chaining.too_few_common_points",
                    strips=[strip_id], photos=[a.left, a.right, b.right],
                    figures={"common_points": len(common), "need": min_common}))
                continue
            src = np.vstack([b.XYZ[[pos_b[p] for p in common]], b.C_left])
            dst = np.vstack([a.XYZ[[pos_a[p] for p in common]], a.C_right])
            mine.append((k, len(problems)))
            problems.append((common, src, dst))
        jobs.append((strip_id, models, first_error, dict(mine)))
    fits = []
    if problems:
        n = max(len(pr[1]) for pr in problems)
        src = np.zeros((len(problems), n, 3))
        dst = np.zeros((len(problems), n, 3))
        w = np.zeros((len(problems), n))
        mask = np.zeros((len(problems), n), bool)
        for i, (common, sk, dk) in enumerate(problems):
            src[i, :len(sk)], dst[i, :len(dk)] = sk, dk
            w[i, :len(sk)] = np.r_[np.ones(len(common)), pc_weight]
            mask[i, :len(sk)] = True
        robust = ["huber" if len(pr[0]) >= 4 else "none" for pr in problems]
        fits = fit_similarity_batch(src, dst, w, robust, mask)
    out = []
    for strip_id, models, first_error, where in jobs:
        try:
            out.append(_chain(strip_id, models, first_error,
                              {k: (problems[i][0], fits[i]) for k, i in where.items()}))
        except DegenerateGeometryError as e:
            out.append(e)
    return out


def _chain(strip_id, models, first_error, fits) -> StripNetwork:
    """The strip network from the fitted connections (k -> (common points, fit))."""
    if first_error is not None and first_error[0] == 0:
        raise first_error[1]
    for k in range(1, len(models)):
        if first_error is not None and first_error[0] == k:
            raise first_error[1]
        fit = fits[k][1]
        if not fit.ok:
            raise DegenerateGeometryError(f"strip {strip_id}: cannot connect {models[k].label} "
                                          f"to {models[k - 1].label}: {fit.reason}",
                                          code="chaining.connection_failed", strips=[strip_id])
    transforms = [Similarity.identity()]
    connections = []
    for k in range(1, len(models)):
        b = models[k]
        common, fit = fits[k]
        prev = transforms[k - 1]
        t = prev.compose(fit.transform)
        transforms.append(t)
        # residuals in the strip frame: the previous transform's scale and rotation
        res = prev.scale * fit.residuals[:-1] @ prev.R.T
        rw = fit.robust_weights[:-1]
        connections.append(Connection(
            b.index, b.left, b.right, tuple(common), res,
            float(np.sqrt(np.mean(res ** 2))), t.scale,
            tuple(p for p, r in zip(common, rw) if r < 0.5)))
    # points: mean of the connected models (sums in model order, first-seen order of ids)
    ids = np.array([p for m in models for p in m.point_ids], dtype=object)
    X_all = np.concatenate([t.apply(m.XYZ).reshape(-1, 3) for m, t in zip(models, transforms)])
    if len(ids):
        uniq, first, inv = np.unique(ids.astype(str), return_index=True, return_inverse=True)
        rank = np.empty(len(uniq), np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
        code = rank[inv.ravel()]
        point_ids = tuple(ids[np.sort(first)].tolist())
        counts = np.bincount(code, minlength=len(uniq))
        XYZ = np.column_stack([np.bincount(code, X_all[:, a], minlength=len(uniq))
                               for a in range(3)]) / counts[:, None]
    else:
        point_ids, XYZ = (), np.zeros((0, 3))
    # photos: the left photo of model k and the right photo of model k-1 coincide
    photos = [models[0].left] + [m.right for m in models]
    C = {p: [] for p in photos}
    R = {p: [] for p in photos}
    for m, t in zip(models, transforms):
        for p, c, r in ((m.left, m.C_left, m.R_left), (m.right, m.C_right, m.R_right)):
            C[p].append(t.apply(c))
            R[p].append(t.rotate(r))
    net = Network(tuple(photos), _mean_rotations([R[p] for p in photos]),
                  np.array([np.mean(C[p], axis=0) for p in photos]), point_ids, XYZ,
                  frame="strip")
    return StripNetwork(strip_id, net, tuple(models), tuple(connections), tuple(transforms),
                        _connection_warnings(models, connections))


def _mean_rotations(groups):
    """Closest rotation to the mean of each group of rotations, shape (g, 3, 3)."""
    M = np.array([np.mean(np.array(g), axis=0) for g in groups]).reshape(-1, 3, 3)
    U, _, Vt = np.linalg.svd(M)
    D = np.zeros_like(M)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.sign(np.linalg.det(U @ Vt))
    return U @ D @ Vt


def _connection_warnings(models, connections,
                         factor: float = 10.0) -> tuple[Diagnostic, ...]:
    """Connections whose residuals stand out against the strip's: a point the robust
    estimate downweighted whose residual is ``factor`` times the strip's median point
    residual, or a connection RMS ``factor`` times the strip's median (a blunder left in
    the triple overlap).

    The robust weights alone are no test: most connections fit 4 common points and the
    projection centre, whose median scale is that of 4 residuals, and the model
    coordinates' precision varies across a model.  On clean simulated blocks a third of
    the connections downweighted a point (65 of 192 in a 4 x 50-photo block, 3,281 of
    9,980 at 20 x 500), while no point's residual exceeded 8.6 times the strip's median
    (45,025 points); a 0.2 mm image blunder at 1:8000 is 1.6 m in the model, some 40
    times it."""
    out = []
    med = float(np.median([c.rms for c in connections])) if connections else 0.0
    q = [np.sqrt(np.mean(c.residuals ** 2, axis=1)) for c in connections]
    q_med = float(np.median(np.concatenate(q))) if q else 0.0
    for m, c, qc in zip(models[1:], connections, q):  # connection k joins models[k]
        label, named = m.label, {"strips": [m.strip], "models": [m.name]}
        far = [(p, x / q_med) for p, x in zip(c.points, qc)
               if p in c.downweighted and q_med > 0 and x > factor * q_med]
        if far:
            out.append(warning("chaining.connection_downweighted", f"connection of {label}: "
                               f"point(s) {', '.join(p for p, _ in far)} downweighted by the "
                               f"robust estimate, residual {max(r for _, r in far):.0f} "
                               "times the strip's median", points=[p for p, _ in far],
                               figures={"ratio_to_median": max(r for _, r in far)}, **named))
        if med > 0 and c.rms > factor * med and len(connections) >= 3:
            worst = c.points[int(np.argmax(np.sum(c.residuals ** 2, axis=1)))]
            out.append(warning("chaining.connection_outlier", f"connection of {label}: "
                               f"residual RMS {c.rms:.2e} is {c.rms / med:.0f} times the "
                               f"strip's median; check point {worst}", points=[worst],
                               figures={"rms": c.rms, "ratio_to_median": c.rms / med},
                               **named))
    return tuple(out)


def strip_models(block_ro: BlockRO, strip_id: str,
                 models: Sequence[StereoModel] | None = None) -> tuple[StereoModel, ...]:
    """The models of one strip for chaining, in flight order.

    Parameters
    ----------
    block_ro : BlockRO
        The relative orientations (of the strip at least).
    strip_id : str
    models : sequence of StereoModel, optional
        Already formed from ``block_ro`` (any strips); default: formed here.

    Raises
    ------
    DegenerateGeometryError
        Naming the strip and model when its relative orientation failed: chaining needs
        every model of a strip.
    """
    mine = block_ro.of_strip(strip_id)
    for m in mine:
        if not m.ok:
            raise DegenerateGeometryError(f"strip {strip_id}: relative orientation of "
                                          f"{m.label} failed: {m.result.reason}",
                                          code="chaining.ro_failed", strips=[strip_id],
                                          photos=[m.left, m.right])
    if models is None:
        models = form_models(BlockRO(block_ro.block_name, mine, block_ro.options))
    return tuple(m for m in models if m.strip == strip_id)
