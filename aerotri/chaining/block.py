"""Block assembly from strips: the initial values of the block adjustment.

1. every strip is built on its own (relative orientation, successive connection);
2. every strip with enough control of its own is oriented on it by the weighted
   similarity (:func:`aerotri.chaining.orient.orient_strip`);
3. a strip without (enough) control is attached to the strips already in the ground
   frame through the tie points in the side overlap: a similarity on those points, whose
   ground coordinates are the oriented neighbours' (their mean when several), together
   with whatever control the strip has; strips are attached greedily, the one with the
   most ties first, so a chain of uncontrolled strips hangs on its controlled neighbours;
4. the block network is the union: a photo takes its strip's pose, a point the mean of
   its coordinates over the strips it is in.

Tie points enter step 3 with a sigma of ``2 m_b sigma_img`` in each axis (m_b the photo
scale number from the oriented neighbour): a loose weight next to control, whose sigma
is cm-level, because a tie's ground coordinates carry the neighbour's strip errors.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from aerotri.chaining.orient import control_of, orient_strip
from aerotri.chaining.strip import StripNetwork, connect_strips, strip_models
from aerotri.diagnostics import Diagnostic, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.similarity import fit_similarity
from aerotri.model import StereoModel
from aerotri.network import Network
from aerotri.relative.block import BlockRO

MIN_TIES = 3


class Attachment(enum.Enum):
    """How a strip reached the ground frame."""

    CONTROL = "control"
    TIES = "ties"
    LEFT_OUT = "left out"


@dataclass(frozen=True)
class StripAttachment:
    """How one strip reached the ground: on its own control, through ties to
    ``neighbours``, or left out (``partial``) for ``reason``."""

    kind: Attachment
    neighbours: tuple[str, ...] = ()
    reason: str = ""

    @property
    def left_out(self) -> bool:
        return self.kind is Attachment.LEFT_OUT

    def __str__(self) -> str:
        if self.kind is Attachment.TIES:
            return f"ties to {', '.join(self.neighbours)}"
        return f"left out: {self.reason}" if self.left_out else "control"


@dataclass(frozen=True, eq=False)
class BlockAssembly:
    """What :func:`assemble_block_detailed` returns.

    Attributes
    ----------
    network : Network
        The block in the ground frame.
    strips : dict of str to Network
        Each strip in the ground frame.
    attached : dict of str to StripAttachment
        How each strip reached the ground: on its control, by ties to others, left out.
    rejected : tuple of (str, int, str)
        (strip, model number, point) rejected in relative orientation.
    warnings : tuple of str
        What chaining found suspicious (connections whose residuals stand out), each
        naming its strip.
    """

    network: Network
    strips: dict[str, Network]
    attached: dict[str, StripAttachment]
    rejected: tuple[tuple[str, int, str], ...]
    warnings: tuple[Diagnostic, ...] = ()

    def __repr__(self) -> str:
        return (f"BlockAssembly({len(self.network.photo_ids)} photos, "
                f"{len(self.network.point_ids)} points, {len(self.strips)} strips, "
                f"{len(self.warnings)} warnings)")


def _scale_number(net: Network, block) -> float:
    H = float(np.median(net.C_m[:, 2]) - np.median(net.XYZ_m[:, 2]))
    f = block.camera_of(net.photo_ids[0]).f_mm / 1000.0
    return abs(H) / f


def _build_strips(block, block_ro: BlockRO, models: Sequence[StereoModel],
                  failed: dict | None = None) -> dict[str, StripNetwork]:
    """Every strip chained on its own (the first failing strip raises, as strip after
    strip would, unless ``failed`` collects strip id -> error), the connections of all
    strips in one batch."""
    formed, got = [], {}
    for s in block.strips:
        try:
            if len(s.photos) < 2:
                raise DegenerateGeometryError(f"strip {s.id}: fewer than two photos, no model",
                                              code="chaining.too_few_photos", strips=[s.id])
            formed.append((s.id, strip_models(block_ro, s.id, models)))
        except DegenerateGeometryError as e:
            got[s.id] = e
    for (sid, _), net in zip(formed, connect_strips(formed)):
        got[sid] = net
    for s in block.strips:
        if isinstance(got[s.id], Exception):
            if failed is None:
                raise got[s.id]
            failed[s.id] = got[s.id]
    return {s.id: got[s.id] for s in block.strips if s.id not in (failed or {})}


def assemble_block_detailed(block, *, block_ro: BlockRO, models: Sequence[StereoModel],
                            partial: bool = False) -> BlockAssembly:
    """Strips -> block in the ground frame (see the module docstring).

    Parameters
    ----------
    block : Block
    block_ro : BlockRO
        The relative orientations of the block's models
        (:func:`aerotri.relative.block.orient_block`).
    models : sequence of StereoModel
        The models formed from ``block_ro`` (:func:`aerotri.model.form_models`).
    partial : bool
        Leave out the strips that do not chain or cannot be put on the ground (their
        reason in ``attached``, :attr:`Attachment.LEFT_OUT`) instead of raising: the pieces
        that do chain, as seeds of block growing (:func:`aerotri.chaining.grow.grow_block`).

    Raises
    ------
    DegenerateGeometryError
        Naming the strip (and its models) that cannot be built, or that has neither
        control nor enough tie points to the others.
    """
    failed: dict | None = {} if partial else None
    built = _build_strips(block, block_ro, models, failed)
    attached = {sid: StripAttachment(Attachment.LEFT_OUT, reason=str(e))
                for sid, e in (failed or {}).items()}
    ground_nets, reasons = _orient_on_control(block, built, attached)
    pending = [sid for sid in built if sid not in ground_nets]
    while pending:
        sid, ties, pos = _best_tied(built, pending, ground_nets)
        sn = built[sid]
        if len(ties) < MIN_TIES and partial:
            for sid in pending:
                attached[sid] = StripAttachment(
                    Attachment.LEFT_OUT, reason=f"{reasons[sid]}; too few ties to the oriented "
                    "strips")
            break
        if len(ties) < MIN_TIES:
            labels = ", ".join(m.label for m in sn.models)
            raise DegenerateGeometryError(
                f"strip {sid} ({labels}) cannot be put into the block: "
                f"{reasons[sid]}; and it shares {len(ties)} tie point(s) with the oriented "
                f"strips (need {MIN_TIES}). Add control to strip {sid} or measure tie "
                "points in its side overlap", code="chaining.strip_unattached", strips=[sid],
                figures={"ties": len(ties), "need": MIN_TIES})
        ground_nets[sid], neighbours = _attach_by_ties(block, sid, sn, ties, pos, ground_nets)
        attached[sid] = StripAttachment(Attachment.TIES, tuple(neighbours))
        pending.remove(sid)
    rejected = tuple((sid, m + 1, p) for sid, sn in built.items() for m, p in sn.rejected)
    warnings = tuple(replace(w, message=f"strip {sid}: {w}") for sid, sn in built.items()
                     for w in sn.warnings)
    return BlockAssembly(_union(block, ground_nets), ground_nets, attached, rejected,
                         warnings + _untied(built))


def _orient_on_control(block, built, attached):
    """Every built strip that its own control orients: the ground networks, and why each
    other strip could not be (``attached`` gains the controlled ones)."""
    ground_nets, reasons = {}, {}
    for sid, sn in built.items():
        try:
            ground_nets[sid] = orient_strip(sn, block.ground, "similarity").network
            attached[sid] = StripAttachment(Attachment.CONTROL)
        except DegenerateGeometryError as e:
            reasons[sid] = str(e)
    if not ground_nets:
        raise DegenerateGeometryError(
            "no strip of the block can be oriented on its own control: "
            + "; ".join(reasons.values()), code="chaining.no_strip_on_control",
            strips=list(reasons))
    return ground_nets, reasons


def _best_tied(built, pending, ground_nets):
    """The pending strip with the most tie points to the oriented ones: its id, the rows of
    its ties and every oriented position of each point (id -> [(strip, X)])."""
    best = None
    for sid in pending:
        sn = built[sid].network
        pos = {}
        for oid, onet in ground_nets.items():
            for i, p in enumerate(onet.point_ids):
                pos.setdefault(p, []).append((oid, onet.XYZ_m[i]))
        ties = [i for i, p in enumerate(sn.point_ids) if p in pos]
        if best is None or len(ties) > len(best[1]):
            best = (sid, ties, pos)
    return best


def _attach_by_ties(block, sid, sn, ties, pos, ground_nets):
    """Strip ``sid`` on the ground through its ties (at their mean oriented positions) and
    its own control: its ground network and the strips it was tied to."""
    net = sn.network
    tie_ids = [net.point_ids[i] for i in ties]
    tgt = np.array([np.mean([x for _, x in pos[p]], axis=0) for p in tie_ids])
    neighbours = sorted({o for p in tie_ids for o, _ in pos[p]})
    m_b = _scale_number(ground_nets[neighbours[0]], block)
    sig = 2.0 * m_b * block.camera_of(net.photo_ids[0]).sigma_mm / 1000.0
    rows_c, known_c, W_c = control_of(net.point_ids, block.ground)
    tie_set = set(ties)
    keep = [k for k, r in enumerate(rows_c) if r not in tie_set]
    src = np.vstack([net.XYZ_m[ties], net.XYZ_m[rows_c[keep]]])
    dst = np.vstack([tgt, known_c[keep]])
    W = np.vstack([np.full((len(ties), 3), 1.0 / sig ** 2), W_c[keep]])
    fit = fit_similarity(src, dst, W, robust="huber" if len(ties) >= 5 else "none")
    if not fit.ok:
        raise DegenerateGeometryError(
            f"strip {sid}: cannot attach it to strip(s) {', '.join(neighbours)} through "
            f"its {len(ties)} tie points: {fit.reason}", code="chaining.attach_failed",
            strips=[sid, *neighbours])
    t = fit.transform
    return Network(net.photo_ids, t.rotate(net.R_photo_to_frame), t.apply(net.C_m),
                   net.point_ids, t.apply(net.XYZ_m)), neighbours


def _union(block, ground_nets) -> Network:
    """The oriented strips as one network in block order: each photo once, each point at
    the mean of its strips' positions."""
    photos, R, C = [], [], []
    seen = set()
    for s in block.strips:
        if s.id not in ground_nets:
            continue                     # left out (partial)
        gn = ground_nets[s.id]
        for p in s.photos:
            if p in seen:
                continue
            seen.add(p)
            i = gn.photo_index(p)
            photos.append(p)
            R.append(gn.R_photo_to_frame[i])
            C.append(gn.C_m[i])
    sums, counts = {}, {}
    for s in block.strips:
        if s.id not in ground_nets:
            continue
        gn = ground_nets[s.id]
        for p, X in zip(gn.point_ids, gn.XYZ_m):
            sums[p] = sums.get(p, 0.0) + X
            counts[p] = counts.get(p, 0) + 1
    pids = tuple(sums)
    return Network(tuple(photos), np.array(R), np.array(C), pids,
                   np.array([sums[p] / counts[p] for p in pids]).reshape(-1, 3), frame="ground")


def _untied(built: dict[str, StripNetwork]) -> tuple[Diagnostic, ...]:
    """A warning per strip that shares fewer than :data:`MIN_TIES` points with all the
    other strips: it stands on its own control only, the block does not check it."""
    if len(built) < 2:
        return ()
    n_strips: dict[str, int] = {}
    for sn in built.values():
        for p in set(sn.network.point_ids):
            n_strips[p] = n_strips.get(p, 0) + 1
    out = []
    for sid, sn in built.items():
        n = sum(n_strips[p] > 1 for p in set(sn.network.point_ids))
        if n < MIN_TIES:
            out.append(warning("chaining.strip_untied", f"strip {sid} shares {n} tie point(s) "
                               "with the other strips: it is tied to nothing else and stands "
                               "on its own control only", strips=[sid],
                               figures={"ties": n, "need": MIN_TIES}))
    return tuple(out)
