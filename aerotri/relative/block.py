"""Relative orientation of the models of a :class:`aerotri.block.Block` (:func:`orient_block`,
the one path from a block to its RO results).  No file access here; the report (JSON,
table) is laid out in :mod:`aerotri.report.build` and :mod:`aerotri.report.tables`.

Policy for every caller (``aerotri ro``, chaining, the independent-model adjustment):

* different cameras: when the two photos of a pair have different camera constants, the
  right image's coordinates are scaled by f_left / f_right (the ray (x, y, -f_r) is
  parallel to (x f_l / f_r, y f_l / f_r, -f_l)), so the model is solved with f_left
  exactly, and with the left camera's image precision;
* image precision: ``ROOptions.sigma_mm`` is replaced by the left camera's ``sigma_mm``
  (one :func:`aerotri.relative.solve_batch` call per distinct precision);
* fewest points: the RO engine's own minimum (5 common points; 6 for any blunder check).
  A model with fewer comes back failed with the engine's reason, like any other failure;
  what to do with a failed model is the caller's decision;
* tolerance from the data: with the default tolerance rejection (``reject =
  "tolerance"``, neither ``tolerance_mm`` nor ``tolerance_k``) the robust scale of the
  residual y-parallaxes (:func:`observed_scale_mm`, pooled over the models of one image
  precision) is compared with the a-priori sigma of a y-parallax (sqrt(2) sigma), first
  on the points the a-priori rejection kept (blunders are out, their least-squares smear
  does not inflate it), then, if that exceeds :data:`OPTIMISTIC` times the a-priori
  value, on the first solution without rejection.  When both do, the models are solved
  again with a tolerance of :data:`TOLERANCE_K` times the unrejected scale (a warning
  names both numbers); else the a-priori tolerance stays;
* control is the datum: when the rejection removes every control point of a model, they
  are kept in it (``used`` again, a warning names them with their residuals); the
  adjustment's own tests judge them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from aerotri.accuracy import CONTROL_ROLES
from aerotri.diagnostics import Diagnostic, warning
from aerotri.errors import AerotriError
from aerotri.geometry.robust import robust_scale
from aerotri.relative import ROOptions, ROResult, solve_batch

OPTIMISTIC = 1.5
"""The a-priori sigma counts as optimistic when the observed y-parallax scale exceeds it
by more than this factor (the MAD of a few dozen residuals scatters by ~20 %)."""
TOLERANCE_K = 3.0
"""Tolerance of a residual y-parallax in observed robust sigmas, as the a-priori scheme's
3 sigma."""
MIN_SCALE_POINTS = 10
"""Fewest residuals (pooled) for an observed scale."""


@dataclass(frozen=True, eq=False)
class ModelRO:
    """The RO of one model of a block.

    Attributes
    ----------
    strip, left, right : str
        Strip id (``"-"`` for a pair that is no model of the block) and photo ids.
    point_ids : tuple of str, shape (n,)
        The common points, in the order of the image coordinates and of ``result``.
    xy_left_mm, xy_right_mm : ndarray, shape (n, 2), mm
        Image coordinates given to the RO, reduced to the principal point; the right ones
        scaled by f_left / f_right (see the module docstring).
    f_mm : float
        Camera constant of the model (the left camera's), mm.
    result : ROResult
    index : int
        0-based position of the model in its strip (-1 for a pair that is no model).
    sigma_mm : float
        Image precision the model was solved with (the left camera's), mm.
    """

    strip: str
    left: str
    right: str
    point_ids: tuple[str, ...]
    xy_left_mm: np.ndarray
    xy_right_mm: np.ndarray
    f_mm: float
    result: ROResult
    index: int = -1
    sigma_mm: float = float("nan")

    @property
    def ok(self) -> bool:
        return bool(self.result.ok)

    @property
    def label(self) -> str:
        """``model 2 (a-b)``, as chaining and adjustment messages name a model."""
        return f"model {self.index + 1} ({self.left}-{self.right})"

    def __repr__(self) -> str:
        state = "ok" if self.ok else f"failed: {self.result.reason}"
        return (f"ModelRO(strip={self.strip!r}, {self.left}-{self.right}, "
                f"{len(self.point_ids)} points, {state})")


@dataclass(frozen=True, eq=False)
class BlockRO:
    """The relative orientations of the selected models of a block, in block order.

    Iterating gives the :class:`ModelRO` of each model; ``len`` is their number.

    Attributes
    ----------
    block_name : str
    models : tuple of ModelRO
    options : ROOptions
        The options asked for (``sigma_mm`` is replaced per model, see ``ModelRO``).
    warnings : tuple of aerotri.diagnostics.Diagnostic
        The policy's decisions: a tolerance taken from the observed y-parallaxes, control
        points kept against the rejection (see the module docstring).
    """

    block_name: str
    models: tuple[ModelRO, ...]
    options: ROOptions
    warnings: tuple[Diagnostic, ...] = ()

    def __iter__(self):
        return iter(self.models)

    def __len__(self) -> int:
        return len(self.models)

    def __getitem__(self, i: int) -> ModelRO:
        return self.models[i]

    @property
    def failed(self) -> tuple[ModelRO, ...]:
        return tuple(m for m in self.models if not m.ok)

    def of_strip(self, strip_id: str) -> tuple[ModelRO, ...]:
        """The models of one strip, in flight order."""
        return tuple(m for m in self.models if m.strip == strip_id)

    def __repr__(self) -> str:
        return (f"BlockRO({self.block_name!r}, {len(self.models)} models, "
                f"{len(self.failed)} failed, method={self.options.method!r})")


def select_models(block, strip=None, pair=None) -> list[tuple[str, int, str, str]]:
    """(strip, index, left, right) of the models asked for (index -1 for a pair that is no
    model of the block).

    Raises
    ------
    AerotriError
        Unknown strip, or a pair that is not two photos of the block.
    """
    if pair is not None:
        left, right = map(str, pair)
        for p in (left, right):
            if p not in block.photo_camera:
                raise AerotriError(f"photo {p!r} is not in the block; photos: "
                                   f"{', '.join(block.photos)}", code="ro.unknown_photo",
                                   photos=[p])
        owner = next((m for m in block.models if (m.left, m.right) == (left, right)), None)
        sid = owner.strip if owner is not None else "-"
        if strip is not None and sid != strip:
            raise AerotriError(f"pair {left} {right} is not a model of strip {strip!r}",
                               code="ro.not_a_model", photos=[left, right], strips=[strip])
        return [(sid, owner.index if owner is not None else -1, left, right)]
    if strip is not None:
        try:
            s = block.strip(str(strip))
        except KeyError as e:
            raise AerotriError(str(e.args[0]), code="ro.unknown_strip",
                               strips=[str(strip)]) from None
        return [(m.strip, m.index, m.left, m.right) for m in s.models]
    return [(m.strip, m.index, m.left, m.right) for m in block.models]


def orient_block(block, opts: ROOptions | None = None, strip=None, pair=None) -> BlockRO:
    """Relative orientation of every selected model, one batch per image precision.

    Parameters
    ----------
    block : aerotri.block.Block
    opts : ROOptions, optional
        Default ``ROOptions()``; ``sigma_mm`` is replaced by the left camera's precision.
    strip : str, optional
        Only the models of this strip.
    pair : (str, str), optional
        Only this photo pair (need not be a model of the block).

    Returns
    -------
    BlockRO
        Every selected model, failed ones included (``ModelRO.ok``, ``result.reason``).

    Raises
    ------
    AerotriError
        Unknown strip, or a pair that is not two photos of the block.
    """
    opts = ROOptions() if opts is None else opts
    data = []
    for s, index, left, right in select_models(block, strip, pair):
        ids, xl, xr = block.pair(left, right)
        cl, cr = block.camera_of(left), block.camera_of(right)
        xr = xr * (cl.f_mm / cr.f_mm) if cr.f_mm != cl.f_mm else xr
        data.append((s, index, left, right, tuple(ids), xl, xr, cl.f_mm, cl.sigma_mm))
    out: list[ModelRO | None] = [None] * len(data)
    warnings = []
    data_driven = (opts.reject == "tolerance" and opts.tolerance_mm is None
                   and opts.tolerance_k is None)
    for sigma in sorted({d[8] for d in data}):
        idx = [i for i, d in enumerate(data) if d[8] == sigma]
        L, R, f, mask, ids = _batch([data[i] for i in idx])
        o = replace(opts, sigma_mm=sigma)
        results = solve_batch(L, R, f, o, mask=mask, point_ids=ids)
        # after the a-priori rejection the blunders are out: what is left shows the noise
        if data_driven and observed_scale_mm(results) > OPTIMISTIC * math.sqrt(2.0) * sigma:
            scale = observed_scale_mm(solve_batch(L, R, f, replace(o, reject="none"),
                                                  mask=mask, point_ids=ids))
            if scale > OPTIMISTIC * math.sqrt(2.0) * sigma:
                o = replace(o, tolerance_mm=TOLERANCE_K * scale)
                results = solve_batch(L, R, f, o, mask=mask, point_ids=ids)
                warnings.append(warning(
                    "ro.sigma_optimistic", f"image sigma {1000 * sigma:.2f} um (a-priori "
                    f"y-parallax sigma {1000 * math.sqrt(2.0) * sigma:.1f} um); the models "
                    f"show {1000 * scale:.1f} um: relative orientation rejects y-parallaxes "
                    f"over {1000 * TOLERANCE_K * scale:.0f} um ({TOLERANCE_K:g} x observed)",
                    figures={"sigma_um": 1000 * sigma, "observed_um": 1000 * scale,
                             "tolerance_um": 1000 * TOLERANCE_K * scale}))
        for i, res in zip(idx, results):
            s, index, left, right, pids, xl, xr, fm, sg = data[i]
            out[i] = ModelRO(s, left, right, pids, xl, xr, float(fm),
                             _trim(res, len(pids)), index, float(sg))
    if opts.reject != "none":
        warnings += _keep_control(out, block.ground)
    return BlockRO(str(block.name), tuple(out), opts, tuple(warnings))


def _batch(rows):
    """(left, right, f, mask, point_ids) arrays of :func:`solve_batch` for models given as
    (strip, index, left, right, ids, xl, xr, f, sigma) rows, padded to the longest."""
    n = max([len(r[4]) for r in rows] + [1])
    m = len(rows)
    L = np.zeros((m, n, 2))
    R = np.zeros((m, n, 2))
    mask = np.zeros((m, n), bool)
    ids = []
    for k, r in enumerate(rows):
        k_n = len(r[4])
        L[k, :k_n], R[k, :k_n], mask[k, :k_n] = r[5], r[6], True
        ids.append(r[4] + tuple(f"pad{j}" for j in range(k_n, n)))
    f = np.array([r[7] for r in rows])
    return L, R, f, mask, ids


def observed_scale_mm(results) -> float:
    """Robust scale of the y-parallaxes of solved models, mm (NaN with too few points).

    1.4826 median(|v_i| / sqrt(r_i)) over the used points with redundancy of the models
    that solved (``r_i`` the redundancy numbers, so that the scale is that of an
    observation, not of a residual); pooled because a model of 6 points has 1 redundancy.
    """
    z = []
    for res in results:
        if not res.ok or res.redundancy_numbers is None:
            continue
        r = np.asarray(res.redundancy_numbers, float)
        v = np.asarray(res.residuals_mm, float)[:len(r)]
        ok = np.asarray(res.used, bool)[:len(r)] & np.isfinite(r) & (r > 0.05) & np.isfinite(v)
        z.append(np.abs(v[ok]) / np.sqrt(r[ok]))
    z = np.concatenate(z) if z else np.zeros(0)
    if len(z) < MIN_SCALE_POINTS:
        return math.nan
    return robust_scale(z, center=False)


def _keep_control(models, ground) -> list[Diagnostic]:
    """Put back the control points of every model whose rejection removed all of them (the
    model's entry in ``models`` gets a result with them used: the elements stay those
    solved without them, the points are the datum of the model); one warning per such
    model."""
    if ground is None:
        return []
    out = []
    for k, mr in enumerate(models):
        r = mr.result
        if not r.ok or not r.rejected:
            continue
        ctrl = [i for i, p in enumerate(mr.point_ids)
                if (g := ground.get(p)) is not None and ground.roles[g] in CONTROL_ROLES]
        used = np.asarray(r.used, bool)
        if not ctrl or used[ctrl].any():
            continue
        used = used.copy()
        used[ctrl] = True
        back = [mr.point_ids[i] for i in ctrl]
        desc = ", ".join(f"{p} ({1000 * abs(r.residuals_mm[i]):.0f} um)"
                         for p, i in zip(back, ctrl))
        kept = replace(r, used=used, rejected=[p for p in r.rejected if p not in set(back)],
                       rejected_residuals_mm={p: v for p, v in r.rejected_residuals_mm.items()
                                              if p not in set(back)})
        models[k] = replace(mr, result=kept)
        out.append(warning("ro.control_kept", f"strip {mr.strip} {mr.label}: the rejection "
                           f"removed all its control points; kept: {desc}", points=back,
                           strips=[mr.strip], models=[f"{mr.strip}:{mr.index}"]))
    return out


def _trim(res: ROResult, n: int) -> ROResult:
    """The result without the padding rows of its batch (the one place that trims)."""
    return res.trimmed(n)
