"""Decimated copies of the Panda's visual meshes (``robot_meshes="decimated"``).

pybullet_data's ``franka_panda/meshes/visual/*.obj`` (links 1-6, hand, finger) have 102k
triangles in all (the finger counted twice), drawn once per render pass; on Mesa llvmpipe
that is a main cost of a 640x480 EGL frame. This module simplifies each of them by quadric
error decimation (Garland and Heckbert, open3d's ``TriangleMesh.simplify_quadric_decimation``)
to ``fraction`` of its triangles (default 0.2: 20.5k) and writes a URDF that points at the
copies.

How pybullet colours these OBJs: it merges all ``usemtl`` groups of an OBJ into one graphics
shape with one texture, ``colors.png`` (the first ``map_Kd``), and the URDF is loaded without
``URDF_USE_MATERIAL_COLORS_FROM_MTL``, so the URDF's white material is the base colour (the
``.mtl`` diffuse colours change nothing: all set to red, the render stays the same); the
white and dark-grey parts come from the texture at each corner's UV (every group samples one
shade: checked by sampling colors.png at the groups' UVs; faces without UVs render white).
So each group is decimated on its own (its border weighted so that neighbouring groups still
meet), keeps its ``usemtl`` (the ``.mtl`` files are copied unchanged), and each new corner
takes the UV of the nearest original corner of its group (a group without UVs stays
without) and the normal of the nearby original corner that best matches its triangle. The
renders match the visual meshes' closely (docs/sim_bridge.md, "Robot meshes").

Deterministic: fixed formatting, the same bytes on every build (a test rebuilds and compares),
so same seed -> bit-identical images holds. The OBJ texts are built once per process and
fraction (``_decimated_objs``): 1.3-2 s of CPU, plus about 2 s to import open3d, at the first
reset of the first decimated Workcell.
"""

from __future__ import annotations

import functools
import shutil
from pathlib import Path

import numpy as np

VISUAL_MESHES = ("link1", "link2", "link3", "link4", "link5", "link6", "hand", "finger")
DEFAULT_FRACTION = 0.2
MIN_GROUP_TRIANGLES = 16  # a small group (a label, a screw head) is kept whole below this
BOUNDARY_WEIGHT = 100.0  # keeps group borders in place, so neighbouring groups still meet
NEIGHBOURS = 8  # original corners searched for a new corner's normal and UV


def _root() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda"


def _parse_obj(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, list[tuple[str, list[tuple[int, int, int]]]]]:
    """(v (N, 3), vt (M, 2), vn (K, 3), mtllib line, [(material, corners)]); a corner is
    (v index, vt index or -1, vn index or -1), three per triangle (polygons fan-triangulated)."""
    v: list[list[float]] = []
    vt: list[list[float]] = []
    vn: list[list[float]] = []
    groups: list[tuple[str, list[tuple[int, int, int]]]] = []
    mtllib = ""
    for line in text.splitlines():
        if line.startswith("v "):
            v.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("vt "):
            vt.append([float(x) for x in line.split()[1:3]])
        elif line.startswith("vn "):
            vn.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("mtllib "):
            mtllib = line.strip()
        elif line.startswith("usemtl "):
            groups.append((line.split(maxsplit=1)[1].strip(), []))
        elif line.startswith("f "):
            if not groups:
                groups.append(("", []))
            corners = []
            for c in line.split()[1:]:
                parts = c.split("/") + ["", ""]
                corners.append((int(parts[0]) - 1, int(parts[1]) - 1 if parts[1] else -1,
                                int(parts[2]) - 1 if parts[2] else -1))
            for k in range(1, len(corners) - 1):
                groups[-1][1].extend((corners[0], corners[k], corners[k + 1]))
    return (np.array(v, float), np.array(vt, float).reshape(-1, 2), np.array(vn, float).reshape(-1, 3), mtllib,
            groups)


def _face_normals(pos: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Unit normals (m, 3) of triangles (z where degenerate)."""
    fn = np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]])
    norm = np.linalg.norm(fn, axis=1, keepdims=True)
    return np.where(norm > 1e-15, fn / np.maximum(norm, 1e-15), np.array([0.0, 0.0, 1.0]))


def _decimate_group(v: np.ndarray, vt: np.ndarray, vn: np.ndarray, corners: list[tuple[int, int, int]],
                    fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Simplify one material group. Returns (vertices (n, 3), triangles (m, 3), normals
    (m, 3, 3) per corner, UVs (m, 3, 2) per corner or None when the group has none).

    A new corner takes the normal of one of the NEIGHBOURS original corners nearest to its
    vertex: the one whose normal is closest to the new triangle's own, so smooth surfaces
    keep their smooth shading and sharp edges stay sharp (recomputed vertex normals streak
    on the long thin triangles the decimation leaves on cylinders). Its UV is that of the
    nearest original corner with one, so the colour regions stay where they were."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    c = np.array(corners, dtype=np.int64).reshape(-1, 3, 3)  # (triangles, corner, v/vt/vn)
    used, tri = np.unique(c[..., 0], return_inverse=True)
    tri = tri.reshape(-1, 3)
    pos = v[used]
    old_face_n = _face_normals(v, c[..., 0])
    if len(tri) > MIN_GROUP_TRIANGLES:
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(pos), o3d.utility.Vector3iVector(tri))
        target = max(MIN_GROUP_TRIANGLES, int(round(fraction * len(tri))))
        mesh = mesh.simplify_quadric_decimation(target, boundary_weight=BOUNDARY_WEIGHT)
        mesh.remove_degenerate_triangles()
        mesh.remove_unreferenced_vertices()
        pos, tri = np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles).copy()
    flat = c.reshape(-1, 3)
    corner_pos = v[flat[:, 0]]
    corner_n = np.where((flat[:, 2] >= 0)[:, None], vn[np.maximum(flat[:, 2], 0)] if len(vn) else 0.0,
                        np.repeat(old_face_n, 3, axis=0))
    corner_n /= np.maximum(np.linalg.norm(corner_n, axis=1, keepdims=True), 1e-15)
    k = min(NEIGHBOURS, len(flat))
    _, near = cKDTree(corner_pos).query(pos, k=k)  # (n, k) original corners near each new vertex
    near = near.reshape(len(pos), k)
    cand = near[tri]  # (m, 3, k)
    score = np.einsum("mckd,md->mck", corner_n[cand], _face_normals(pos, tri))
    pick = np.take_along_axis(cand, score.argmax(axis=2)[..., None], axis=2)[..., 0]  # (m, 3)
    normals = corner_n[pick]
    uv = None
    if (flat[:, 1] >= 0).any():
        has = flat[:, 1] >= 0
        _, nearest = cKDTree(corner_pos[has]).query(pos)
        uv = vt[flat[has, 1]][nearest][tri]  # the UV of the nearest corner (colour regions stay where they were)
    return pos, tri, normals, uv


def decimate_obj(text: str, fraction: float) -> tuple[str, int, int]:
    """An OBJ text simplified group by group: (new OBJ text, triangles before, after)."""
    v, vt, vn, mtllib, groups = _parse_obj(text)
    lines = ["# decimated by sim_bridge.core.panda_meshes (open3d quadric decimation)"]
    if mtllib:
        lines.append(mtllib)
    n_v = n_vn = n_vt = 0
    before = after = 0
    for name, corners in groups:
        if not corners:
            continue
        before += len(corners) // 3
        pos, tri, normals, uv = _decimate_group(v, vt, vn, corners, fraction)
        after += len(tri)
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in pos]
        lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in normals.reshape(-1, 3)]
        if uv is not None:
            lines += [f"vt {a:.6f} {b:.6f}" for a, b in uv.reshape(-1, 2)]
        lines.append(f"g {name or 'group'}")
        if name:
            lines.append(f"usemtl {name}")
        vi = (tri + 1 + n_v).tolist()
        ni = (np.arange(3 * len(tri)).reshape(-1, 3) + 1 + n_vn).tolist()  # vn (and vt) per corner
        if uv is not None:
            ti = (np.arange(3 * len(tri)).reshape(-1, 3) + 1 + n_vt).tolist()
            lines += [f"f {a}/{x}/{p} {b}/{y}/{q} {c}/{z}/{r}"
                      for (a, b, c), (x, y, z), (p, q, r) in zip(vi, ti, ni)]
            n_vt += 3 * len(tri)
        else:
            lines += [f"f {a}//{p} {b}//{q} {c}//{r}" for (a, b, c), (p, q, r) in zip(vi, ni)]
        n_v += len(pos)
        n_vn += 3 * len(tri)
    return "\n".join(lines) + "\n", before, after


@functools.lru_cache(maxsize=4)
def _decimated_objs(fraction: float) -> tuple[tuple[str, str, int, int], ...]:
    """(mesh name, OBJ text, triangles before, after) of every visual mesh; once per process."""
    visual = _root() / "meshes" / "visual"
    return tuple((name, *decimate_obj((visual / f"{name}.obj").read_text(), fraction)) for name in VISUAL_MESHES)


def triangle_counts(fraction: float = DEFAULT_FRACTION) -> tuple[int, int]:
    """Triangles of the visual meshes (the finger counted twice, as the URDF draws it) before and after."""
    before = after = 0
    for name, _, b, a in _decimated_objs(float(fraction)):
        k = 2 if name == "finger" else 1
        before, after = before + k * b, after + k * a
    return before, after


def decimated_urdf(directory, fraction: float = DEFAULT_FRACTION) -> str:
    """Write the decimated visual meshes (with their .mtl files and colors.png) and a copy
    of panda.urdf that draws them into ``directory``; return the URDF's path. Collision
    meshes, links 0 and 7 (drawn with their collision meshes already) and the
    kinematics are unchanged."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    root = _root()
    visual = root / "meshes" / "visual"
    out = Path(directory) / "panda_decimated"
    out.mkdir(parents=True, exist_ok=True)
    for name, text, _, _ in _decimated_objs(float(fraction)):
        (out / f"{name}.obj").write_text(text)
        shutil.copyfile(visual / f"{name}.mtl", out / f"{name}.mtl")
    shutil.copyfile(visual / "colors.png", out / "colors.png")
    text = (root / "panda.urdf").read_text().replace("package://meshes/visual/", str(out) + "/")
    text = text.replace("package://meshes/", str(root / "meshes") + "/")
    urdf = Path(directory) / "panda_decimated.urdf"
    urdf.write_text(text)
    return str(urdf)
