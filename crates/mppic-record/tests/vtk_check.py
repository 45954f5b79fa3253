#!/usr/bin/env python3
"""Opens the VTK files written by `export_vtk` with VTK's own readers and
checks them against the values the Rust test wrote (expected.json).

usage: vtk_check.py VTK_DIR EXPECTED_JSON   (exit 0 and "VTK CHECK OK" on success)
"""
import json
import math
import os
import sys
import xml.etree.ElementTree as ET

import vtk

failures = []


def as_list(a):
    """A 1-component vtkDataArray as a list (no numpy needed)."""
    return [a.GetValue(i) for i in range(a.GetNumberOfTuples())]


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def close(a, b, tol=0.0):
    return abs(a - b) <= tol * max(1.0, abs(b))


def read_pvd(path):
    """(time, file) pairs of a .pvd collection.

    VTK's Python wrapping (Debian python3-vtk9) has no PVD reader (that one,
    vtkPVDReader, is ParaView's), so the collection is read as the XML it is;
    every file it names is then opened with VTK's XML readers.
    """
    root = ET.parse(path).getroot()
    check(root.get("type") == "Collection", f"{path}: type is Collection")
    entries = [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]
    for _, f in entries:
        check(os.path.isfile(os.path.join(os.path.dirname(path), f)), f"{path}: {f} exists")
    return entries


def main():
    out_dir, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path) as f:
        exp = json.load(f)
    nx, ny, nz = exp["cells"]
    ncells = nx * ny * nz
    times = exp["times"]

    fields = read_pvd(os.path.join(out_dir, "fields.pvd"))
    parcels = read_pvd(os.path.join(out_dir, "parcels.pvd"))
    check([t for t, _ in fields] == times, f"fields.pvd times {fields} == {times}")
    check([t for t, _ in parcels] == times, f"parcels.pvd times {parcels} == {times}")
    check(len(fields) == len(exp["frames"]), "one field file per frame")

    for k, ((_, ffile), (_, pfile), fr) in enumerate(zip(fields, parcels, exp["frames"])):
        # Cell fields: rectilinear grid, cell data.
        r = vtk.vtkXMLRectilinearGridReader()
        r.SetFileName(os.path.join(out_dir, ffile))
        r.Update()
        g = r.GetOutput()
        check(g.GetNumberOfCells() == ncells, f"{ffile}: {g.GetNumberOfCells()} cells == {ncells}")
        check(list(g.GetDimensions()) == [nx + 1, ny + 1, nz + 1], f"{ffile}: node dims")
        for axis, coords in enumerate([g.GetXCoordinates(), g.GetYCoordinates(), g.GetZCoordinates()]):
            c = as_list(coords)
            o, h = exp["origin"][axis], exp["spacing"][axis]
            want = [o + i * h for i in range(exp["cells"][axis] + 1)]
            check(all(close(a, b) for a, b in zip(c, want)) and len(c) == len(want),
                  f"{ffile}: axis {axis} coordinates {list(c)} == {want}")
        cd = g.GetCellData()
        for name, values in fr["fields"].items():
            a = cd.GetArray(name)
            check(a is not None, f"{ffile}: cell array {name}")
            if a is None:
                continue
            v = as_list(a)
            check(a.GetNumberOfTuples() == ncells and a.GetNumberOfComponents() == 1,
                  f"{ffile}: {name} size")
            check(a.GetDataType() == vtk.VTK_DOUBLE, f"{ffile}: {name} is Float64")
            check(all(v[i] == values[i] for i in range(ncells)), f"{ffile}: {name} values")
        u = cd.GetArray("fluid_velocity")
        check(u is not None and u.GetNumberOfComponents() == 3, f"{ffile}: fluid_velocity vector")
        if u is not None:
            for c in (0, ncells - 1):
                want = [fr["fields"]["fluid_velocity_" + x][c] for x in "xyz"]
                check(list(u.GetTuple3(c)) == want, f"{ffile}: fluid_velocity[{c}]")
        # Cell (i, j, k) of the grid is value index i + nx*(j + ny*k): check one.
        i, j, kk = nx - 1, 1, nz - 1
        cid = g.ComputeCellId([i, j, kk])
        idx = i + nx * (j + ny * kk)
        check(cd.GetArray("pressure").GetValue(cid) == fr["fields"]["pressure"][idx],
              f"{ffile}: cell ({i},{j},{kk}) ordering")

        # Parcels: poly data, one vertex per parcel.
        r = vtk.vtkXMLPolyDataReader()
        r.SetFileName(os.path.join(out_dir, pfile))
        r.Update()
        p = r.GetOutput()
        n = len(fr["position"])
        check(p.GetNumberOfPoints() == n, f"{pfile}: {p.GetNumberOfPoints()} points == {n}")
        check(p.GetNumberOfVerts() == n, f"{pfile}: {p.GetNumberOfVerts()} verts == {n}")
        pd = p.GetPointData()
        for name, comps in [("velocity", 3), ("radius", 1), ("count", 1), ("species", 1)]:
            a = pd.GetArray(name)
            check(a is not None, f"{pfile}: point array {name}")
            if a is None:
                continue
            check(a.GetNumberOfTuples() == n and a.GetNumberOfComponents() == comps,
                  f"{pfile}: {name} size {a.GetNumberOfTuples()}x{a.GetNumberOfComponents()}")
        for q in range(n):
            check(list(p.GetPoint(q)) == fr["position"][q], f"{pfile}: position[{q}]")
            check(list(pd.GetArray("velocity").GetTuple3(q)) == fr["velocity"][q], f"{pfile}: velocity[{q}]")
            check(pd.GetArray("radius").GetValue(q) == fr["radius"][q], f"{pfile}: radius[{q}]")
            check(pd.GetArray("count").GetValue(q) == fr["count"][q], f"{pfile}: count[{q}]")
            check(pd.GetArray("species").GetValue(q) == fr["species"][q], f"{pfile}: species[{q}]")
        if n:
            check(pd.GetArray("species").GetDataType() == vtk.VTK_UNSIGNED_SHORT, f"{pfile}: species is UInt16")

    print(f"checked {len(fields)} frames with VTK {vtk.vtkVersion.GetVTKVersion()}")
    if failures:
        print(f"{len(failures)} failures")
        sys.exit(1)
    print("VTK CHECK OK")


if __name__ == "__main__":
    main()
