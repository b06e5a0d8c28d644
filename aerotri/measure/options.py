"""Options of ``aerotri measure`` (one frozen object, as :class:`AdjustOptions`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from aerotri.errors import AerotriError
from aerotri.measure.features import SiftSettings

DEFAULT_POINTS = "gruber:16"


@dataclass(frozen=True)
class MeasureOptions:
    """What to measure and how.

    Attributes
    ----------
    points : str
        ``gruber:6|9|12|16`` (the standard positions of every model), ``all`` (every
        consistent track) or a number N (N tracks per model spread over its overlap).
    cross_points : int
        Tracks kept per verified pair of neighbouring strips (spread over the overlap).
    neighbours : int
        Photos of other strips paired with each photo (nearest first).
    min_overlap : float
        Predicted overlap a non-successive pair needs to be matched.
    sigma_px : float
        Precision of one measured coordinate, pixels (written as the camera's sigma).
    ground_height_m : float
        Terrain height in the GNSS altitude's datum, m (the flying height is altitude minus
        it; it only sizes the predicted footprints).
    turn_deg : float
        Heading change that ends a strip.
    sift : SiftSettings
    """

    points: str = DEFAULT_POINTS
    cross_points: int = 6
    neighbours: int = 6
    min_overlap: float = 0.2
    sigma_px: float = 0.5
    ground_height_m: float = 0.0
    turn_deg: float = 30.0
    sift: SiftSettings = field(default_factory=SiftSettings)

    @classmethod
    def of(cls, options: MeasureOptions | None = None, **changes) -> MeasureOptions:
        return replace(options or cls(), **changes)


def parse_points(spec: str) -> tuple[str, int]:
    """``("gruber", 6|9|12|16)``, ``("all", 0)`` or ``("per_model", N)`` from ``--points``."""
    s = str(spec).strip().lower()
    if s == "all":
        return "all", 0
    if s.startswith("gruber"):
        n = s.partition(":")[2] or "9"
        if n in ("6", "9", "12", "16"):
            return "gruber", int(n)
    elif s.isdigit() and int(s) > 0:
        return "per_model", int(s)
    raise AerotriError(f"--points {spec!r}: give gruber:6, gruber:9, gruber:12, gruber:16, "
                       "all, or a number of points per model", code="measure.bad_points")
