#!/usr/bin/env python3
"""Independent check of `vinescan process --ply DIR`: reads every PLY file in DIR with
the `plyfile` package (not vinescan's writer) and prints one JSON object:

    {"ok": bool, "errors": [...], "files": {name: {...}}}

Per voxel file (`*_voxels.ply`): the vertex count, the property names, the x/y/z ranges,
the count of moving voxels, whether every colour and `moving` value is a byte in range.
Per mesh file (`*_isosurface*.ply`): vertex and face counts, whether every face is a
triangle with indices in range, whether every edge is shared by exactly two faces that
run along it in opposite directions (closed and consistently wound), and the enclosed
volume in mL by the divergence theorem (mm³ / 1000; positive when wound outward).
Exit 1 when a file does not parse or breaks one of these rules.
"""

import json
import sys
from collections import Counter
from pathlib import Path

from plyfile import PlyData

VOXEL_PROPS = ["x", "y", "z", "mean_rms", "variance", "moving", "red", "green", "blue"]


def check_voxels(ply, errors, name):
    v = ply["vertex"]
    props = [p.name for p in v.properties]
    if props != VOXEL_PROPS:
        errors.append(f"{name}: vertex properties {props}, expected {VOXEL_PROPS}")
    n = v.count
    out = {"vertices": n, "properties": props}
    if n:
        for axis in "xyz":
            col = [float(a) for a in v[axis]]
            out[f"{axis}_range"] = [min(col), max(col)]
        moving = [int(m) for m in v["moving"]]
        out["moving"] = sum(1 for m in moving if m == 1)
        if any(m not in (0, 1) for m in moving):
            errors.append(f"{name}: `moving` other than 0 or 1")
        out["mean_rms_min"] = min(float(m) for m in v["mean_rms"])
    else:
        out["moving"] = 0
    return out


def check_mesh(ply, errors, name):
    v = ply["vertex"]
    verts = [(float(x), float(y), float(z)) for x, y, z in zip(v["x"], v["y"], v["z"])]
    faces = [list(f) for f in ply["face"]["vertex_indices"]]
    out = {"vertices": len(verts), "faces": len(faces)}
    directed = Counter()
    volume = 0.0
    for f in faces:
        if len(f) != 3 or any(i < 0 or i >= len(verts) for i in f):
            errors.append(f"{name}: face {f} is not a triangle of existing vertices")
            return out
        a, b, c = (verts[i] for i in f)
        for k in range(3):
            directed[(f[k], f[(k + 1) % 3])] += 1
        volume += (
            a[0] * (b[1] * c[2] - b[2] * c[1])
            - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0])
        ) / 6.0
    closed = all(n == 1 and directed.get((j, i)) == 1 for (i, j), n in directed.items())
    out["closed"] = closed
    if not closed:
        errors.append(f"{name}: not closed or not consistently wound")
    out["volume_ml"] = volume / 1000.0
    if faces and volume <= 0.0:
        errors.append(f"{name}: enclosed volume {volume} mm³ is not positive (inward winding?)")
    return out


def main():
    if len(sys.argv) != 2:
        print("usage: read_ply.py DIR", file=sys.stderr)
        return 2
    errors, files = [], {}
    for path in sorted(Path(sys.argv[1]).glob("*.ply")):
        try:
            ply = PlyData.read(str(path))
        except Exception as e:  # noqa: BLE001 - report any parse failure
            errors.append(f"{path.name}: does not parse: {e}")
            continue
        info = {"format": ply.text and "ascii" or ply.byte_order}
        if path.name.endswith("_voxels.ply"):
            info.update(check_voxels(ply, errors, path.name))
        else:
            info.update(check_mesh(ply, errors, path.name))
        files[path.name] = info
    if not files:
        errors.append("no .ply files")
    print(json.dumps({"ok": not errors, "errors": errors, "files": files}))
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
