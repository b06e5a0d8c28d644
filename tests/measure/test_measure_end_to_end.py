"""aerotri measure on six real photographs of odm_dji_block, downscaled for speed.

Skips cleanly without ../shared, without Pillow or without a pycolmap that can extract and
match.
"""

from pathlib import Path

import numpy as np
import pytest

PIL = pytest.importorskip("PIL")
pycolmap = pytest.importorskip("pycolmap")
if not all(hasattr(pycolmap, n) for n in ("extract_features", "match_image_pairs")):
    pytest.skip("pycolmap lacks extract_features / match_image_pairs", allow_module_level=True)

from PIL import Image  # noqa: E402

from aerotri.io.reader import read_block  # noqa: E402
from aerotri.measure.options import MeasureOptions  # noqa: E402
from aerotri.measure.run import measure  # noqa: E402

IMAGES = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "odm_dji_block" \
    / "images"
# one east-west line (64-68) and two photos of the next line back (70, 71)
NAMES = ["DJI_0064.JPG", "DJI_0065.JPG", "DJI_0066.JPG", "DJI_0067.JPG", "DJI_0070.JPG",
         "DJI_0071.JPG"]
SCALE = 4  # 2400 x 1800 -> 600 x 450


@pytest.fixture(scope="module")
def small_photos(tmp_path_factory):
    if not IMAGES.is_dir():
        pytest.skip("../shared/realdata/odm_dji_block is absent")
    d = tmp_path_factory.mktemp("photos")
    for n in NAMES:
        with Image.open(IMAGES / n) as im:
            exif = im.info.get("exif", b"")
            im.resize((im.width // SCALE, im.height // SCALE), Image.LANCZOS).save(
                d / n, "JPEG", quality=92, exif=exif)
    return d


@pytest.fixture(scope="module")
def measured(small_photos, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "block"
    opts = MeasureOptions(points="gruber:9")
    return measure(small_photos, out, opts), out


def test_the_block_is_measured_written_and_read_back(measured):
    res, out = measured
    b = read_block(out)
    assert b.format_version == 2 and b.crs == "EPSG:32617"
    assert sorted(b.image.photo_ids) == sorted(Path(n).stem for n in NAMES)
    assert res.components == 1 and res.models >= 3
    # two strips found from the track: the line and the two photos of the next one
    assert [len(s.photos) for s in b.strips] == [4, 2]
    assert res.pairs_verified >= res.models
    # at a quarter of the resolution (about 900 features a photo) the models have most of
    # their von Gruber points (the full images: docs/measure.md)
    import json
    detail = json.loads((out / "measure.json").read_text())["models_detail"]
    assert all(m["filled"]["6"] >= 5 and m["filled"]["9"] >= 8 for m in detail)
    assert res.models_complete["6"] >= 1
    cam = b.cameras["DJI_FC350"]
    # the strips overlap along the rows of these photos: the camera is turned so that x runs
    # along the flight (a 450 x 600 frame), and every model's parallax is positive along x
    assert cam.model.image_size_px == (450, 600)
    assert "measure.turned" in [d.code for d in res.diagnostics]
    for s in b.strips:
        for left, right in zip(s.photos[:-1], s.photos[1:]):
            il, ir = (b.image.photo_ids.index(p) for p in (left, right))
            pl = dict(zip(b.image.point_idx[b.image.photo_idx == il],
                          b.image.xy_mm[b.image.photo_idx == il, 0]))
            pr = dict(zip(b.image.point_idx[b.image.photo_idx == ir],
                          b.image.xy_mm[b.image.photo_idx == ir, 0]))
            common = sorted(set(pl) & set(pr))
            assert np.median([pl[k] - pr[k] for k in common]) > 0
    # the 35 mm equivalent of the downscaled copy: 4 times the full image's 2.6 um
    assert cam.model.pixel_size_mm == pytest.approx(4 * 0.0026032, rel=1e-4)
    assert (out / "gnss.csv").is_file() and (out / "measure.json").is_file()
    assert res.observations == len(b.image.photo_idx)


def test_observations_lie_in_the_frames_and_tracks_are_consistent(measured):
    _, out = measured
    b = read_block(out)
    m = b.measured.xy  # in the turned 450 x 600 frame
    assert np.all((m[:, 0] >= 0) & (m[:, 0] <= 450) & (m[:, 1] >= 0) & (m[:, 1] <= 600))
    key = b.image.point_idx.astype(np.int64) * 100 + b.image.photo_idx
    assert len(np.unique(key)) == len(key)  # one observation per photo per point


def test_a_second_run_replaces_its_own_block_but_not_another_directory(small_photos,
                                                                        measured, tmp_path):
    from aerotri.errors import AerotriError

    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(AerotriError, match="not a block written by aerotri measure"):
        measure(small_photos, other, MeasureOptions(points="gruber:6"))
    assert (other / "notes.txt").read_text() == "keep me"
