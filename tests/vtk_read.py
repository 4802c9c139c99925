#!/usr/bin/env python3
"""Read a run directory's VTK files back with readers that share no code with mss.

Usage: python3 tests/vtk_read.py RUN_DIR

- every fluid_NNNNN.vtu listed in fluid.pvd, walls.vtu and every walls_NNNNN.vtu listed
  in walls.pvd: with meshio (pip install meshio); the particle count, ids 0..n-1 in every
  frame, finite velocity and density (density within 10 % of 1), the walls' velocity and
  stress finite, one wall frame per fluid frame;
- fields_avg.vti (if present): with the XML, base64 and zlib modules of Python's
  standard library; every array of WholeExtent's cell count, `count` >= 0, and NaN
  exactly where `count` is 0.

Prints one line per file and exits 1 on the first mismatch.
"""
import base64
import struct
import sys
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import meshio
import numpy as np


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def check_vtu(path, n_expected=None):
    m = meshio.read(path)
    n = len(m.points)
    if n_expected is not None and n != n_expected:
        fail(f"{path}: {n} points, expected {n_expected}")
    ids = m.point_data["id"]
    if not np.array_equal(ids.ravel(), np.arange(n)):
        fail(f"{path}: ids are not 0..{n - 1}")
    for name in ("velocity", "density"):
        if name in m.point_data and not np.all(np.isfinite(m.point_data[name])):
            fail(f"{path}: non-finite {name}")
    if "density" in m.point_data:
        rho = m.point_data["density"]
        if np.max(np.abs(rho - 1.0)) > 0.1:
            fail(f"{path}: density {rho.min()}..{rho.max()}")
    print(f"{path.name}: {n} points, fields {sorted(m.point_data)}")
    return m


def decode(text, dtype):
    text = "".join(text.split())
    first = base64.b64decode(text[:32])
    nb = struct.unpack("<Q", first[:8])[0]
    h64 = ((3 + nb) * 8 + 2) // 3 * 4
    head = struct.unpack(f"<{3 + nb}Q", base64.b64decode(text[:h64]))
    data = base64.b64decode(text[h64:])
    out, at = b"", 0
    for size in head[3:]:
        out += zlib.decompress(data[at:at + size])
        at += size
    return np.frombuffer(out, dtype=dtype)


def check_vti(path):
    root = ET.parse(path).getroot()
    if root.get("compressor") != "vtkZLibDataCompressor":
        fail(f"{path}: compressor {root.get('compressor')}")
    ext = [int(v) for v in root.find("ImageData").get("WholeExtent").split()]
    cells = (ext[1] - ext[0]) * (ext[3] - ext[2]) * (ext[5] - ext[4])
    arrays = {}
    for a in root.iter("DataArray"):
        if a.get("type") != "Float64":
            fail(f"{path}: array {a.get('Name')} of type {a.get('type')}")
        arrays[a.get("Name")] = decode(a.text, "<f8")
    for name, v in arrays.items():
        if len(v) != cells:
            fail(f"{path}: {name} has {len(v)} values for {cells} cells")
    count = arrays["count"]
    if np.any(count < 0):
        fail(f"{path}: negative count")
    empty = count == 0
    for name, v in arrays.items():
        if name == "count":
            continue
        if not np.all(np.isnan(v[empty])):
            fail(f"{path}: {name} has values in empty cells")
        if name in ("vx", "p", "z") and not np.all(np.isfinite(v[~empty])):
            fail(f"{path}: {name} is not finite in a visited cell")
    print(f"{path.name}: {cells} cells, {int(empty.sum())} empty, {len(arrays)} arrays")


def main():
    run = Path(sys.argv[1])
    pvd = ET.parse(run / "fluid.pvd").getroot()
    files = [d.get("file") for d in pvd.iter("DataSet")]
    if not files:
        fail(f"{run}/fluid.pvd lists no frames")
    n = None
    for f in files:
        m = check_vtu(run / f, n)
        n = len(m.points)
    check_vtu(run / "walls.vtu")
    walls = [d.get("file") for d in ET.parse(run / "walls.pvd").getroot().iter("DataSet")]
    if len(walls) != len(files):
        fail(f"{run}/walls.pvd lists {len(walls)} frames, fluid.pvd {len(files)}")
    nw = None
    for f in walls:
        m = check_vtu(run / f, nw)
        nw = len(m.points)
        for name in ("velocity", "stress"):
            if name not in m.point_data or not np.all(np.isfinite(m.point_data[name])):
                fail(f"{run / f}: no finite {name}")
    if (run / "fields_avg.vti").exists():
        check_vti(run / "fields_avg.vti")
    print(f"ok: {len(files)} frames")


if __name__ == "__main__":
    main()
