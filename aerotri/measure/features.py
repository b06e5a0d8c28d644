"""SIFT features, matching of the chosen pairs and two-view verification, by pycolmap.

Features and matches live in a COLMAP database on disk (``database.db`` in the work
directory), so that memory stays bounded by one image's features however large the block:
pycolmap extracts into it, matches the pairs of a pair list (``pairs.txt``, the pairs of
:mod:`aerotri.measure.pairs` only) and verifies each pair by its two-view geometry (RANSAC
on the essential matrix with the EXIF focal length, the fundamental matrix and a
homography; pycolmap keeps the inliers of the model it chooses).  The verified inlier
matches are read back pair by pair.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.errors import AerotriError


@dataclass(frozen=True)
class SiftSettings:
    """What pycolmap is asked for.

    Attributes
    ----------
    max_features : int
        Features per image (SIFT's strongest).
    max_image_size : int
        Larger images are downscaled for extraction (keypoints come back in the full
        image's pixels); -1: never.
    first_octave : int
        -1 upsamples the image first (more, finer features, four times the work); 0 not.
    threads : int
        Extraction and matching threads (-1: all cores).
    max_error_px : float
        RANSAC inlier threshold of the two-view verification, pixels.
    min_inliers : int
        A pair with fewer verified matches is no pair.
    """

    max_features: int = 8192
    max_image_size: int = -1
    first_octave: int = 0
    threads: int = -1
    max_error_px: float = 4.0
    min_inliers: int = 15


def require_pycolmap():
    try:
        import pycolmap
    except ImportError as e:
        raise AerotriError("aerotri measure needs pycolmap (pip install 'aerotri[measure]'): "
                           f"{e}", code="measure.no_pycolmap") from e
    for name in ("extract_features", "match_image_pairs", "Database"):
        if not hasattr(pycolmap, name):
            raise AerotriError(f"pycolmap {getattr(pycolmap, '__version__', '?')} has no "
                               f"{name}: aerotri measure needs pycolmap >= 3.12",
                               code="measure.no_pycolmap")
    return pycolmap


def _quiet():
    # COLMAP logs every image through glog on stderr; the progress bar says enough
    os.environ.setdefault("GLOG_minloglevel", "2")
    logging.getLogger("pycolmap").setLevel(logging.WARNING)
    import pycolmap

    with contextlib.suppress(AttributeError, TypeError):
        pycolmap.logging.minloglevel = 2  # warnings and errors only


def extract(database: Path, image_dir: Path, names: list[str], settings: SiftSettings):
    """SIFT features of ``names`` (paths relative to ``image_dir``) into ``database``."""
    pycolmap = require_pycolmap()
    _quiet()
    opt = pycolmap.FeatureExtractionOptions()
    opt.num_threads = settings.threads
    opt.max_image_size = settings.max_image_size
    opt.sift.max_num_features = settings.max_features
    opt.sift.first_octave = settings.first_octave
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    pycolmap.extract_features(database, image_dir, image_names=list(names),
                              camera_mode=pycolmap.CameraMode.PER_IMAGE,
                              reader_options=reader, extraction_options=opt,
                              device=pycolmap.Device.cpu)


def match(database: Path, names: list[str], pairs: np.ndarray, settings: SiftSettings,
          workdir: Path):
    """Match and verify the listed pairs (indices into ``names``) in ``database``."""
    pycolmap = require_pycolmap()
    _quiet()
    pair_file = Path(workdir) / "pairs.txt"
    pair_file.write_text("".join(f"{names[a]} {names[b]}\n" for a, b in pairs))
    mopt = pycolmap.FeatureMatchingOptions()
    mopt.num_threads = settings.threads
    popt = pycolmap.ImportedPairingOptions()
    popt.match_list_path = str(pair_file)
    vopt = pycolmap.TwoViewGeometryOptions()
    vopt.min_num_inliers = settings.min_inliers
    vopt.ransac.max_error = settings.max_error_px
    vopt.ransac.random_seed = 27  # the same matches on every run
    pycolmap.match_image_pairs(database, matching_options=mopt, pairing_options=popt,
                               verification_options=vopt, device=pycolmap.Device.cpu)


def _config_name(pycolmap, config) -> str:
    try:
        return pycolmap.TwoViewGeometryConfiguration(int(config)).name
    except (TypeError, ValueError, AttributeError):
        return str(config).split(".")[-1]


def read_features(database: Path, names: list[str], pairs: np.ndarray):
    """Keypoints of every photo and verified matches of every listed pair.

    Returns
    -------
    keypoints : list of ndarray (k, 2)
        Column, row of each feature (pixels from the top-left corner of the image, the
        centre of the first pixel at (0.5, 0.5): COLMAP's convention and FORMAT v2's).
    matches : dict of (int, int) to ndarray (m, 2) of int
        Inlier matches of each verified pair (feature of the first photo, of the second).
    config : dict of (int, int) to str
        The two-view model pycolmap verified each pair with.
    """
    pycolmap = require_pycolmap()
    db = pycolmap.Database.open(str(database))
    try:
        ids = {im.name: im.image_id for im in db.read_all_images()}
        missing = [n for n in names if n not in ids]
        if missing:
            raise AerotriError(f"pycolmap extracted no features from {', '.join(missing[:5])}"
                               " (likely cause: an image it cannot decode)",
                               code="measure.no_features", photos=missing)
        keypoints = [np.asarray(db.read_keypoints(ids[n]), float)[:, :2].reshape(-1, 2)
                     if db.exists_keypoints(ids[n]) else np.zeros((0, 2)) for n in names]
        matches, config = {}, {}
        for a, b in pairs:
            ia, ib = ids[names[a]], ids[names[b]]
            if not db.exists_two_view_geometry(ia, ib):
                continue
            tvg = db.read_two_view_geometry(ia, ib)
            m = np.asarray(tvg.inlier_matches, int).reshape(-1, 2)
            if len(m) == 0:
                continue
            # read_two_view_geometry(ia, ib) gives the matches in the order asked for
            matches[(int(a), int(b))] = m
            config[(int(a), int(b))] = _config_name(pycolmap, tvg.config)
        return keypoints, matches, config
    finally:
        db.close()
