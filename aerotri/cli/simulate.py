"""``aerotri simulate [OPTIONS] OUTPUT``: write a seeded synthetic block with truth/.

Every :class:`aerotri.simulation.SimulationConfig` field has an option; ``--preset`` starts
from a preset (``area1``..``area6``, ``demo``) and the options given replace its values.
The canonical command (preset, then the options given, then the output directory's name)
is recorded in ``truth/README``, so ``aerotri simulate --preset area1 area1`` run in
``sample_blocks/`` reproduces the shipped block byte for byte.

``--crs CRS --origin LON,LAT[,H]`` simulates the block on the curved earth at that
geographic centre and writes its ground coordinates in the CRS (the two go together).
"""

from __future__ import annotations

import shlex
from pathlib import Path

import click

from aerotri.errors import AerotriError
from aerotri.io.atomic import atomic_dir
from aerotri.io.truth import write_simulation
from aerotri.simulation import CONTROL_LAYOUTS, SimulationConfig
from aerotri.simulation import preset as get_preset
from aerotri.simulation import simulate as run

_POS = click.FloatRange(min=0, min_open=True)
_NN = click.FloatRange(min=0)
# (config field, option, click type, help); the option value None means "not given"
_OPTIONS = [
    ("name", "--name", str, "Block name (default: the preset's, else the OUTPUT name)."),
    ("description", "--description", str, "Description for block.toml."),
    ("seed", "--seed", click.IntRange(min=0), "Seed of every random stream."),
    ("n_strips", "--strips", click.IntRange(min=1), "Number of strips."),
    ("photos_per_strip", "--photos", click.IntRange(min=2), "Photos per strip."),
    ("f_mm", "--f", _POS, "Camera constant, mm."),
    ("format_mm", "--format", (_POS, _POS), "Frame size along x and y, mm."),
    ("H_m", "--height", _POS, "Flying height above the mean terrain, m."),
    ("forward_overlap", "--forward-overlap", click.FloatRange(0.5, 1, max_open=True),
     "Forward overlap, fraction (0.6)."),
    ("side_overlap", "--side-overlap", click.FloatRange(0, 1, max_open=True),
     "Side overlap, fraction (0.3)."),
    ("terrain_Z_m", "--terrain-z", float, "Mean terrain height, m."),
    ("relief_m", "--relief", _NN, "Amplitude of the random terrain relief, m."),
    ("origin_m", "--origin-xy", (float, float),
     "Plan X, Y of the first photo of strip 1, m (without --crs: the ground X, Y)."),
    ("tilt_sigma_deg", "--tilt-sigma", _NN, "Sigma of omega and phi, degrees."),
    ("kappa_sigma_deg", "--kappa-sigma", _NN, "Sigma of the swing about the heading, deg."),
    ("kappa_max_deg", "--kappa-max", _NN,
     "Extra swing uniform in [-max, max], degrees (e.g. 25 for large kappa)."),
    ("position_sigma_m", "--position-sigma", _NN,
     "Horizontal deviation of the projection centres from the flight plan, m."),
    ("height_sigma_m", "--height-sigma", _NN, "Variation of the flying height, m."),
    ("alternate", "--alternate/--no-alternate", bool,
     "Fly strips alternately east and west (kappa ~ pi on westward strips)."),
    ("tie_points", "--tie-points", click.Choice(["6", "9", "12", "16"]),
     "Standard point positions per model."),
    ("jitter_mm", "--jitter", _NN, "Max offset of a point from its standard position, mm."),
    ("control", "--control", click.Choice(CONTROL_LAYOUTS),
     ("Control layout: strip (ends and middle of every strip), block (perimeter "
      "planimetry and height chains), corners (4 full points at the block corners), "
      "corners-chains (corners plus height control at both ends of every strip), none.")),
    ("block_xy_every", "--block-xy-every", click.IntRange(min=1),
     "Block layout: planimetric control on the perimeter every k bases."),
    ("block_z_every", "--block-z-every", click.IntRange(min=1),
     "Block layout: height-control chains across the strips every m bases."),
    ("n_check", "--check", click.IntRange(min=0), "Exact number of check points."),
    ("sigma_mm", "--sigma", _NN, "Image noise per coordinate, mm."),
    ("blunder_rate", "--blunder-rate", click.FloatRange(0, 1),
     "Fraction of observations with a blunder."),
    ("blunder_mm", "--blunder-size", _POS, "Blunder size, mm."),
    ("k1_per_mm2", "--k1", float, "Radial distortion k1, mm^-2 (x += x k1 r^2)."),
    ("film_affinity", "--film-affinity", float, "Film affinity (x scale 1 + a)."),
    ("film_shear", "--film-shear", float, "Film shear."),
    ("film_sigma", "--film-sigma", _NN, "Per-photo random film deformation, sigma."),
    ("systematic", "--systematic", str,
     "Named lens errors as self-calibration parameters, FAMILY:NAME=VALUE,... (e.g. "
     "brown:k2=-2e-5,p1=1e-5 or ebner:e3=0.004; docs/camera.md)."),
    ("control_sigma_xy_m", "--control-sigma-xy", _POS, "Control precision X, Y, m."),
    ("control_sigma_z_m", "--control-sigma-z", _POS, "Control precision Z, m."),
    ("control_noise", "--control-noise/--exact-control", bool,
     "Add noise of the control sigmas to the written control coordinates."),
    ("triple_gaps", "--triple-gaps", click.IntRange(min=0),
     "Fault: at this many interior photos the two models share fewer than 2 points."),
    ("gap_keep", "--gap-keep", click.IntRange(0, 1), "Triple-overlap points a gap keeps (0 or 1)."),
    ("control_blunders", "--control-blunders", click.IntRange(min=0),
     "Fault: this many control points get a gross coordinate error."),
    ("control_blunder_m", "--control-blunder-size", _POS, "Control blunder size, m."),
    ("control_blunder_axis", "--control-blunder-axis", click.Choice(["z", "xy"]),
     "Control blunders in height (z) or in plan (xy)."),
    ("exterior", "--exterior", click.Choice(["none", "nominal", "true"]),
     "Write exterior.csv: none, nominal (flight plan) or true."),
    ("crs", "--crs", str,
     ("Simulate on the curved earth and write the ground in this CRS (anything pyproj "
      "accepts, e.g. EPSG:28404); needs --origin.")),
    ("fiducials", "--fiducials", click.Choice(["0", "4", "8"]),
     "Fiducial marks (0, 4 corners, 8 corners and edges), measured with noise; needs "
     "--pixel-size: a FORMAT v2 block in pixels whose interior orientation removes the "
     "per-photo film deformation."),
    ("fiducial_sigma_mm", "--fiducial-sigma", _NN, "Noise of a measured fiducial, mm."),
    ("pixel_size_mm", "--pixel-size", _POS,
     "Write pixels of this size, mm (FORMAT v2): the scan with --fiducials, else a digital "
     "camera."),
    ("gnss", "--gnss/--no-gnss", bool,
     "Write gnss.csv: GNSS antenna positions with noise, per-strip shifts and drifts."),
    ("gnss_sigma_xy_m", "--gnss-sigma-xy", _POS, "GNSS noise in plan, m (and its sigma)."),
    ("gnss_sigma_z_m", "--gnss-sigma-z", _POS, "GNSS noise in height, m."),
    ("gnss_shift_m", "--gnss-shift", _NN, "Sigma of the per-strip GNSS shifts, m."),
    ("gnss_drift_m_per_s", "--gnss-drift", _NN, "Sigma of the per-strip GNSS drifts, m/s."),
    ("gnss_lever_arm_m", "--lever-arm", (float, float, float),
     "Projection centre to antenna in the photo frame (x flight, y left, z up), m."),
    ("gnss_speed_m_s", "--gnss-speed", _POS, "Ground speed (exposure times), m/s."),
    ("imu", "--imu/--no-imu", bool, "Write imu.csv: attitudes with noise and a boresight."),
    ("imu_sigma_deg", "--imu-sigma", _NN, "IMU attitude noise, degrees."),
    ("imu_boresight_deg", "--boresight", (float, float, float),
     "True boresight misalignment omega, phi, kappa, degrees."),
    ("cross_strips", "--cross-strips", click.Choice(["0", "2"]),
     "Cross strips flown along Y over the first and last photo columns (0 or 2)."),
    ("origin_lonlat_h", "--origin", "lonlat",
     ("With --crs: LON,LAT[,H] of the block centre (degrees on the CRS's datum, "
      "ellipsoidal height in m; H defaults to --terrain-z).")),
]


class _LonLatH(click.ParamType):
    """``LON,LAT[,H]``: two or three comma-separated numbers."""

    name = "LON,LAT[,H]"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = [p.strip() for p in str(value).split(",")]
        try:
            nums = tuple(float(p) for p in parts)
        except ValueError:
            nums = ()
        if len(nums) not in (2, 3):
            self.fail(f"expected LON,LAT or LON,LAT,H (degrees, degrees, metres), got "
                      f"{value!r}", param, ctx)
        return nums


def _param_name(field: str) -> str:
    return "opt_" + field


def _add_options(f):
    for field, opt, typ, help_text in reversed(_OPTIONS):
        if typ == "lonlat":
            f = click.option(opt, _param_name(field), type=_LonLatH(), default=None,
                             help=help_text)(f)
        elif typ is bool:
            f = click.option(opt, _param_name(field), default=None, help=help_text)(f)
        elif isinstance(typ, tuple):
            f = click.option(opt, _param_name(field), type=typ, default=None,
                             help=help_text)(f)
        else:
            f = click.option(opt, _param_name(field), type=typ, default=None,
                             help=help_text)(f)
    return f


def _option_text(opt: str, value) -> str:
    """The canonical command-line text of one given option."""
    if "/" in opt:
        on, off = opt.split("/")
        return on if value else off
    if opt == "--origin":
        return f"{opt} " + ",".join(repr(float(v)) for v in value)
    if isinstance(value, tuple):
        return f"{opt} " + " ".join(repr(float(v)) for v in value)
    if isinstance(value, float):
        return f"{opt} {value!r}"
    return f"{opt} {shlex.quote(str(value))}"


@click.command("simulate")
@click.argument("output", type=click.Path(file_okay=False))
@click.option("--preset", type=click.Choice(["demo", "area1", "area2", "area3", "area4",
                                             "area5", "area6"]), default=None,
              help="Start from a preset: the paper's Table 4 areas or the demo block.")
@click.option("--force", is_flag=True, help="Overwrite an existing non-empty OUTPUT.")
@_add_options
def simulate(output, preset, force, **opts):
    """Write a seeded synthetic block with its truth/ to the directory OUTPUT."""

    out = Path(output)
    if out.exists() and not out.is_dir():
        raise AerotriError(f"{output} exists and is not a directory", code="io.output_path")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise AerotriError(f"{output} exists and is not empty; use --force to overwrite it",
                               code="io.output_path")
        if not (out / "truth" / "README").is_file():
            # --force replaces an earlier simulation, never a measured block or other data
            raise AerotriError(
                f"{output} is not an earlier simulation (it has no truth/README): --force "
                "only replaces what 'aerotri simulate' wrote; choose another OUTPUT or remove "
                "it yourself", code="io.output_path")
    given = {}
    parts = ["aerotri", "simulate"] + (["--preset", preset] if preset else [])
    for field, opt, _typ, _ in _OPTIONS:
        v = opts[_param_name(field)]
        if v is None:
            continue
        if field in ("tie_points", "cross_strips", "fiducials"):
            v = int(v)
        given[field] = v
        parts.append(_option_text(opt.split(" ")[0], v))
    if ("crs" in given) != ("origin_lonlat_h" in given):
        if "crs" in given:
            raise click.UsageError(f"--crs {given['crs']} needs --origin LON,LAT[,H]: the "
                                   "longitude, latitude (degrees) and ellipsoidal height of "
                                   "the block centre, e.g. --origin 21,55,100")
        raise click.UsageError("--origin LON,LAT[,H] places the block on the earth and needs "
                               "--crs (e.g. --crs EPSG:28404); for a local block give the "
                               "first photo's X, Y with --origin-xy")
    if preset is None and "name" not in given:
        given["name"] = out.resolve().name or "simulated"
    try:
        cfg = get_preset(preset, **given) if preset else SimulationConfig(**given)
    except TypeError as e:  # pragma: no cover - options and fields are kept in step
        raise AerotriError(f"bad simulation option: {e}") from e
    sim = run(cfg)
    parts.append(shlex.quote(out.resolve().name))
    # written whole: an interrupted run leaves the old one
    with atomic_dir(out, "simulation") as d:
        write_simulation(sim, d, command=" ".join(parts))
    b = sim.block
    click.echo(f"wrote {output}: {len(b.photos)} photos in {len(b.strips)} strips, "
               f"{len(b.image.point_ids)} points ({len(b.ground)} control/check), "
               f"{len(b.image)} observations, {len(sim.truth.blunders)} blunders")
