"""Blocks for the exchange tests: sample_blocks/demo with its true exterior, and a small
noise-free synthetic block with two cameras (one with a principal-point offset), a strip
flown westward (kappa near pi), point names that are not integers, and partial control."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from aerotri.block import Block, Camera, Exterior, GroundPoints, ImageObservations, Strip
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix
from aerotri.io import read_block, write_block

REPO = Path(__file__).resolve().parents[2]


def demo_with_truth(tmp: Path) -> Path:
    """A copy of sample_blocks/demo with truth/exterior.csv as its exterior.csv."""
    dst = tmp / "demo"
    shutil.copytree(REPO / "sample_blocks" / "demo", dst)
    shutil.copy(dst / "truth" / "exterior.csv", dst / "exterior.csv")
    return dst


def synthetic(tmp: Path, name="synth") -> Path:
    rng = np.random.default_rng(7)
    cams = {"rc30": Camera("rc30", 152.4, 0.012, -0.021, (230.0, 230.0), 0.004),
            "dmc": Camera("dmc", 120.0, 0.0, 0.0, (92.16, 165.12), 0.003)}
    H = 1200.0
    photos, R, C, strips, cam_of = [], [], [], [], {}
    for s, (cam, west) in enumerate((("rc30", False), ("dmc", True))):
        ids = []
        for k in range(3):
            pid = f"s{s + 1}_{k + 1}"
            x = (2 - k) * 500.0 if west else k * 500.0
            R.append(opk_to_matrix(*rng.normal(0, 0.03, 2), rng.normal(0, 0.03)
                                   + (np.pi if west else 0.0)))
            C.append([x, s * 700.0, H + rng.normal(0, 3)])
            photos.append(pid)
            ids.append(pid)
            cam_of[pid] = cam
        strips.append(Strip(str(s + 1), ids))
    R, C = np.array(R), np.array(C)
    gx, gy = np.meshgrid(np.arange(-300, 1400, 160.0), np.arange(-300, 1000, 160.0))
    X = np.column_stack([gx.ravel(), gy.ravel(), rng.uniform(-30, 30, gx.size)])
    names = [f"pt-{i:04d}" for i in range(len(X))]
    ph, pt, xy = [], [], []
    for i, p in enumerate(photos):
        cam = cams[cam_of[p]]
        v = (X - C[i]) @ R[i]
        x = -cam.f_mm * v[:, :2] / v[:, 2:3]
        inside = np.all(np.abs(x) < np.array(cam.format_mm) / 2 - 2, axis=1)
        for j in np.flatnonzero(inside):
            ph.append(i)
            pt.append(j)
            xy.append(x[j] + [cam.x0_mm, cam.y0_mm])
    used = np.unique(pt)
    remap = {int(j): k for k, j in enumerate(used)}
    obs = ImageObservations(tuple(photos), tuple(names[j] for j in used), ph,
                            [remap[j] for j in pt], np.array(xy))
    ctrl = used[::7][:6]
    roles = ("control", "check", "horizontal", "vertical", "control", "control")[:len(ctrl)]
    ground = GroundPoints(tuple(names[j] for j in ctrl), roles, X[ctrl],
                          np.full((len(ctrl), 3), 0.05))
    ext = Exterior(tuple(photos), C, matrix_to_opk(R))
    blk = Block(name=name, cameras=cams, photo_camera=cam_of, strips=tuple(strips), image=obs,
                ground=ground, exterior=ext)
    root = write_block(blk, tmp / name)
    # every point's true coordinates beside exterior.csv (as an adjusted report has them)
    with open(root / "points.csv", "w") as fh:
        fh.write("point,X,Y,Z\n")
        for j in used:
            fh.write(f"{names[j]}," + ",".join(repr(float(v)) for v in X[j]) + "\n")
    read_block(root)
    return root
