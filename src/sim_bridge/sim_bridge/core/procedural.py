"""Procedural household objects for cluttered scenes: bowls, mugs with handles, cups, bottles, curved
banana-like objects, plates, books and boards (training families), and pears, rings, capsules, flower
pots, trays and brackets (held-out families).

Every object is a textured visual ``mesh.Mesh`` (object frame = centre of its bounding box, z up in its
rest pose) and a list of convex collision parts (vertex arrays in the same frame, each the convex hull
of one piece: a sector of a thin wall, a segment of a swept tube, a solid body). pybullet takes the parts
as one compound shape (an OBJ file with one ``o`` group per hull), so hollow objects stay hollow (a
banana can lie in a bowl) and the simulation stays stable. The geometry of a named object is fixed
(drawn from a generator seeded by its name); colours and textures are chosen per scene.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from sim_bridge.core import mesh as M
from workcell.errors import SimError
from workcell.records import Symmetry

SEGMENTS = 32  # angular resolution of revolved surfaces


@dataclass
class Shape:
    """The geometry of one object: visual mesh and convex collision parts (object frame, metres)."""

    mesh: M.Mesh
    hulls: list[np.ndarray]
    symmetry: Symmetry = Symmetry.NONE

    @property
    def size(self) -> np.ndarray:
        lo, hi = self.mesh.extents()
        return hi - lo

    def volume(self) -> float:
        return float(sum(trimesh.convex.convex_hull(h).volume for h in self.hulls))


@dataclass(frozen=True)
class ProceduralSpec:
    """A named procedural object: ``family`` in FAMILIES, its ``params`` and its density (kg/m^3 of the
    hull volume; the mass is clipped to [0.03, 0.8] kg)."""

    name: str
    family: str
    params: dict = field(default_factory=dict)
    density: float = 350.0
    friction: float = 0.8

    @property
    def class_id(self) -> str:
        return self.name


# --- helpers ---------------------------------------------------------------------------------


def _centre(shape: Shape) -> Shape:
    lo, hi = shape.mesh.extents()
    c = (lo + hi) / 2.0
    shape.mesh.vertices = shape.mesh.vertices - c
    shape.hulls = [h - c for h in shape.hulls]
    return shape


def _ring(profile: np.ndarray, a0: float, a1: float, n: int = 3) -> np.ndarray:
    """Points of (r, z) ``profile`` revolved over angles a0..a1 (n steps)."""
    out = []
    for a in np.linspace(a0, a1, n):
        out.append(np.stack([profile[:, 0] * np.cos(a), profile[:, 0] * np.sin(a), profile[:, 1]], 1))
    return np.concatenate(out)


def _shell_hulls(outer: np.ndarray, inner: np.ndarray, sectors: int, bands: int) -> list[np.ndarray]:
    """Convex pieces of a thin revolved wall between the (r, z) profiles ``outer`` and ``inner``
    (same length, bottom to top): ``sectors`` around times ``bands`` up."""
    K = len(outer)
    edges = np.linspace(0, K - 1, bands + 1).round().astype(int)
    out = []
    for b in range(bands):
        sl = slice(edges[b], edges[b + 1] + 1)
        prof = np.concatenate([outer[sl], inner[sl]])
        for s in range(sectors):
            a0, a1 = 2 * np.pi * s / sectors, 2 * np.pi * (s + 1) / sectors
            out.append(_ring(prof, a0 - 0.02, a1 + 0.02))
    return out


def _disk_hull(r: float, z0: float, z1: float) -> np.ndarray:
    return _ring(np.array([[r, z0], [r, z1]]), 0.0, 2 * np.pi, 24)


def _revolved_solid(profile: np.ndarray) -> M.Mesh:
    """Closed solid of revolution: side of (r, z) ``profile`` (bottom to top) with flat caps."""
    side = M._revolve(profile, SEGMENTS)
    parts = [side]
    if profile[0, 0] > 1e-4:
        parts.append(M._disk(profile[0, 0], profile[0, 1], False, SEGMENTS))
    if profile[-1, 0] > 1e-4:
        parts.append(M._disk(profile[-1, 0], profile[-1, 1], True, SEGMENTS))
    return M.Mesh.concat(parts)


def _sweep(path: np.ndarray, radii: np.ndarray, sides: int = 14, flatten: float = 1.0) -> M.Mesh:
    """A closed tube of varying radius along a 3-D polyline (ends capped); cross-sections are ellipses
    with the vertical semi-axis ``flatten`` times the horizontal one."""
    P = len(path)
    tang = np.gradient(path, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    verts, uvs, norms = [], [], []
    for i in range(P):
        t = tang[i]
        ref = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        n1 = np.cross(t, ref)
        n1 /= np.linalg.norm(n1)
        n2 = np.cross(t, n1)
        for j in range(sides + 1):
            a = 2 * np.pi * j / sides
            d = np.cos(a) * n1 + flatten * np.sin(a) * n2
            verts.append(path[i] + radii[i] * d)
            nn = np.cos(a) * n1 + np.sin(a) * n2 / max(flatten, 1e-3)
            norms.append(nn / np.linalg.norm(nn))
            uvs.append((j / sides, 0.1 + 0.85 * i / max(P - 1, 1)))
    tris = []
    W = sides + 1
    for i in range(P - 1):
        for j in range(sides):
            a, b = i * W + j, (i + 1) * W + j
            tris += [(a, a + 1, b + 1), (a, b + 1, b)]
    tube = M.Mesh(np.array(verts), np.array(tris), np.array(uvs), np.array(norms))
    caps = []
    for i, sign in ((0, -1.0), (P - 1, 1.0)):
        ring = np.array(verts[i * W : i * W + sides])
        c = path[i]
        v = np.concatenate([[c], ring])
        tri = np.array([(0, 1 + k, 1 + (k + 1) % sides) for k in range(sides)])
        if sign < 0:
            tri = tri[:, ::-1]
        caps.append(M.Mesh(v, tri, np.tile(M.CAP_UV, (len(v), 1)), np.tile(sign * tang[i], (len(v), 1))))
    return M.Mesh.concat([tube, *caps])


def _sweep_hulls(path: np.ndarray, radii: np.ndarray, pieces: int, flatten: float = 1.0) -> list[np.ndarray]:
    m = _sweep(path, radii, 10, flatten)
    W = 11
    P = len(path)
    edges = np.linspace(0, P - 1, pieces + 1).round().astype(int)
    return [m.vertices[edges[k] * W : (edges[k + 1] + 1) * W] for k in range(pieces)]


def _from_trimesh(tm: trimesh.Trimesh) -> M.Mesh:
    """A trimesh (smooth normals) with cylindrical texture coordinates about z."""
    v = np.asarray(tm.vertices, float)
    lo, hi = v.min(0), v.max(0)
    u = (np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi)) % 1.0
    w = 0.1 + 0.85 * (v[:, 2] - lo[2]) / max(hi[2] - lo[2], 1e-6)
    return M.Mesh(v, np.asarray(tm.faces, int), np.stack([u, w], 1), np.asarray(tm.vertex_normals, float))


def _box_mesh(size) -> M.Mesh:
    return M.box(size)


def _box_hull(size, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    s = np.asarray(size, float) / 2.0
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * s
    return corners + np.asarray(centre, float)


# --- training families -------------------------------------------------------------------------


def _bowl(p: dict) -> Shape:
    R, h, wall, foot = p["radius"], p["height"], 0.005, p["foot"]
    t = np.linspace(0.0, 1.0, 9)
    outer = np.stack([foot + (R - foot) * np.sin(t * np.pi / 2), h * (1 - np.cos(t * np.pi / 2))], 1)
    inner = outer.copy()
    inner[:, 0] = np.maximum(outer[:, 0] - wall, 0.0)
    inner[:, 1] = np.maximum(outer[:, 1] + wall * np.cos(t * np.pi / 2), wall)
    inner[-1, 1] = h
    mesh = M.bowl(R, h, wall, foot, SEGMENTS)
    mesh.vertices[:, 2] += h / 2.0
    hulls = [_disk_hull(foot + 0.004, 0.0, wall)] + _shell_hulls(outer, inner, 10, 2)
    return _centre(Shape(mesh, hulls, Symmetry.Z))


def _cup_profiles(r_bot: float, r_top: float, h: float, wall: float) -> tuple[np.ndarray, np.ndarray]:
    z = np.linspace(0.0, h, 5)
    r = r_bot + (r_top - r_bot) * z / h
    outer = np.stack([r, z], 1)
    inner = np.stack([r - wall, np.maximum(z, wall)], 1)
    return outer, inner


def _cup_mesh(r_bot: float, r_top: float, h: float, wall: float) -> M.Mesh:
    outer, inner = _cup_profiles(r_bot, r_top, h, wall)
    m_out = M._revolve(outer, SEGMENTS)
    m_in = M._revolve(inner[::-1], SEGMENTS, v_range=(1.0, 0.1))
    m_in.normals *= -1.0
    rim = M._revolve(np.array([[r_top, h], [r_top - wall, h]]), SEGMENTS)
    rim.uvs[:] = M.CAP_UV
    return M.Mesh.concat(
        [m_out, m_in, rim, M._disk(r_bot, 0.0, False, SEGMENTS), M._disk(r_bot - wall, wall, True, SEGMENTS)]
    )


def _cup_hulls(r_bot: float, r_top: float, h: float, wall: float) -> list[np.ndarray]:
    outer, inner = _cup_profiles(r_bot, r_top, h, wall)
    return [_disk_hull(r_bot, 0.0, wall)] + _shell_hulls(outer, inner, 10, 1)


def _cup(p: dict) -> Shape:
    a = (p["r_bot"], p["r_top"], p["height"], 0.004)
    return _centre(Shape(_cup_mesh(*a), _cup_hulls(*a), Symmetry.Z))


def _handle(r: float, h: float, reach: float, thick: float) -> tuple[M.Mesh, list[np.ndarray]]:
    """A D-shaped handle on the +x side of a cup of radius ``r`` and height ``h``."""
    t = np.linspace(-np.pi / 2, np.pi / 2, 13)
    half = 0.3 * h
    path = np.stack([r - 0.003 + reach * np.cos(t), np.zeros_like(t), h / 2 + half * np.sin(t)], 1)
    radii = np.full(len(t), thick)
    return _sweep(path, radii, 10, 1.0), _sweep_hulls(path, radii, 4)


def _mug(p: dict) -> Shape:
    r, h = p["radius"], p["height"]
    a = (r, r, h, 0.004)
    hm, hh = _handle(r, h, p["reach"], 0.006)
    return _centre(Shape(M.Mesh.concat([_cup_mesh(*a), hm]), _cup_hulls(*a) + hh, Symmetry.NONE))


def _bottle(p: dict) -> Shape:
    r, h, neck = p["radius"], p["height"], p["neck"]
    body = 0.62 * h
    prof = np.array(
        [
            [r, 0.0],
            [r, body],
            [0.8 * r, body + 0.08 * h],
            [neck, body + 0.2 * h],
            [neck, 0.9 * h],
            [neck * 1.15, 0.9 * h],
            [neck * 1.15, h],
        ]
    )
    mesh = _revolved_solid(prof)
    hulls = [_ring(prof[:4], 0, 2 * np.pi, 24), _ring(prof[3:], 0, 2 * np.pi, 16)]
    return _centre(Shape(mesh, hulls, Symmetry.Z))


def _banana(p: dict) -> Shape:
    R, span, rmax = p["bend_radius"], p["span"], p["thickness"]
    t = np.linspace(0.0, 1.0, 17)
    a = -span / 2 + span * t
    path = np.stack([R * np.cos(a) - R, R * np.sin(a), 0.004 * np.sin(np.pi * t)], 1)
    radii = 0.25 * rmax + 0.75 * rmax * np.sin(np.pi * t) ** 0.6
    flat = p.get("flatten", 0.85)
    mesh = _sweep(path, radii, 14, flat)
    return _centre(Shape(mesh, _sweep_hulls(path, radii, 6, flat), Symmetry.NONE))


def _plate(p: dict) -> Shape:
    R, h = p["radius"], p["height"]
    prof = np.array([[0.6 * R, 0.0], [0.65 * R, 0.4 * h], [R, h]])
    top = np.array([[R, h], [0.95 * R, h], [0.62 * R, 0.55 * h], [0.0, 0.55 * h]])
    side = M._revolve(prof, SEGMENTS)
    inner = M._revolve(top, SEGMENTS, v_range=(0.9, 0.1))
    inner.normals *= -1.0
    mesh = M.Mesh.concat([side, inner, M._disk(0.6 * R, 0.0, False, SEGMENTS)])
    hulls = [_ring(np.concatenate([prof, top]), 0, 2 * np.pi, 24)]
    return _centre(Shape(mesh, hulls, Symmetry.Z))


def _slab(p: dict) -> Shape:
    """A book or a board: a flat box."""
    size = (p["length"], p["width"], p["thickness"])
    return _centre(Shape(_box_mesh(size), [_box_hull(size)], Symmetry.NONE))


# --- held-out families ---------------------------------------------------------------------------


def _pear(p: dict) -> Shape:
    r, h = p["radius"], p["height"]
    z = np.linspace(0.0, 1.0, 15)
    # a wide lower bulb and a narrower upper one
    prof_r = r * (0.55 * np.sin(np.pi * np.minimum(z / 0.62, 1.0)) ** 0.7 + 0.45 * np.exp(-(((z - 0.35) / 0.35) ** 2)))
    prof_r = np.maximum(prof_r, 0.25 * r * np.sin(np.pi * z) + 1e-3)
    prof_r[0], prof_r[-1] = 0.45 * r, 0.12 * r
    prof = np.stack([prof_r, z * h], 1)
    mesh = _revolved_solid(prof)
    hulls = [_ring(prof[:9], 0, 2 * np.pi, 20), _ring(prof[8:], 0, 2 * np.pi, 16)]
    return _centre(Shape(mesh, hulls, Symmetry.Z))


def _torus(p: dict) -> Shape:
    R, r = p["major"], p["minor"]
    t = np.linspace(0.0, 2 * np.pi, 33)
    path = np.stack([R * np.cos(t), R * np.sin(t), np.zeros_like(t)], 1)
    radii = np.full(len(t), r)
    mesh = _sweep(path, radii, 12, 1.0)
    return _centre(Shape(mesh, _sweep_hulls(path, radii, 10), Symmetry.Z))


def _capsule(p: dict) -> Shape:
    tm = trimesh.creation.capsule(height=p["length"], radius=p["radius"], count=[16, 16])
    tm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # lying along x
    return _centre(Shape(_from_trimesh(tm), [np.asarray(tm.vertices)], Symmetry.NONE))


def _pot(p: dict) -> Shape:
    a = (p["r_bot"], p["r_top"], p["height"], 0.006)
    return _centre(Shape(_cup_mesh(*a), _cup_hulls(*a), Symmetry.Z))


def _tray(p: dict) -> Shape:
    L, W, h, t = p["length"], p["width"], p["height"], 0.006
    parts = [((L, W, t), (0, 0, t / 2))]
    parts += [((t, W, h), (s * (L - t) / 2, 0, h / 2)) for s in (-1, 1)]
    parts += [((L - 2 * t, t, h), (0, s * (W - t) / 2, h / 2)) for s in (-1, 1)]
    mesh = M.Mesh.concat([_box_mesh(s).transformed(np.eye(3), np.asarray(c, float)) for s, c in parts])
    return _centre(Shape(mesh, [_box_hull(s, c) for s, c in parts], Symmetry.NONE))


def _bracket(p: dict) -> Shape:
    L, W, H, t = p["length"], p["width"], p["height"], p["thickness"]
    parts = [((L, W, t), (L / 2, 0, t / 2)), ((t, W, H), (t / 2, 0, H / 2))]
    mesh = M.Mesh.concat([_box_mesh(s).transformed(np.eye(3), np.asarray(c, float)) for s, c in parts])
    return _centre(Shape(mesh, [_box_hull(s, c) for s, c in parts], Symmetry.NONE))


FAMILIES: dict[str, Callable[[dict], Shape]] = {
    "bowl": _bowl,
    "cup": _cup,
    "mug": _mug,
    "bottle": _bottle,
    "banana": _banana,
    "plate": _plate,
    "book": _slab,
    "board": _slab,
    "pear": _pear,
    "ring": _torus,
    "capsule": _capsule,
    "pot": _pot,
    "tray": _tray,
    "bracket": _bracket,
}

# family -> parameter ranges (uniform, metres / radians); a named object's values are drawn from them
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "bowl": {"radius": (0.06, 0.095), "height": (0.04, 0.065), "foot": (0.025, 0.04)},
    "cup": {"r_bot": (0.025, 0.032), "r_top": (0.034, 0.045), "height": (0.07, 0.11)},
    "mug": {"radius": (0.03, 0.045), "height": (0.075, 0.105), "reach": (0.022, 0.03)},
    "bottle": {"radius": (0.025, 0.04), "height": (0.15, 0.24), "neck": (0.01, 0.015)},
    "banana": {"bend_radius": (0.10, 0.16), "span": (1.0, 1.4), "thickness": (0.014, 0.02)},
    "plate": {"radius": (0.07, 0.11), "height": (0.012, 0.02)},
    "book": {"length": (0.14, 0.22), "width": (0.10, 0.15), "thickness": (0.012, 0.035)},
    "board": {"length": (0.16, 0.26), "width": (0.08, 0.14), "thickness": (0.01, 0.018)},
    "pear": {"radius": (0.03, 0.04), "height": (0.08, 0.10)},
    "ring": {"major": (0.03, 0.045), "minor": (0.009, 0.014)},
    "capsule": {"length": (0.06, 0.12), "radius": (0.015, 0.025)},
    "pot": {"r_bot": (0.03, 0.04), "r_top": (0.045, 0.06), "height": (0.06, 0.09)},
    "tray": {"length": (0.16, 0.22), "width": (0.10, 0.15), "height": (0.02, 0.035)},
    "bracket": {"length": (0.08, 0.14), "width": (0.03, 0.05), "height": (0.05, 0.09), "thickness": (0.008, 0.012)},
}

TRAIN_FAMILIES = {"bowl": 3, "cup": 2, "mug": 3, "bottle": 3, "banana": 2, "plate": 2, "book": 3, "board": 2}
HELDOUT_FAMILIES = {"pear": 2, "ring": 2, "capsule": 2, "pot": 2, "tray": 1, "bracket": 2}


def _named(families: dict[str, int]) -> dict[str, ProceduralSpec]:
    out = {}
    for fam, n in families.items():
        for i in range(n):
            name = f"{fam}_{i}"
            rng = np.random.default_rng(zlib.crc32(name.encode()))
            params = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANGES[fam].items()}
            out[name] = ProceduralSpec(name, fam, params, density=120.0 if fam in ("bowl", "plate") else 350.0)
    return out


TRAIN: dict[str, ProceduralSpec] = _named(TRAIN_FAMILIES)
HELDOUT: dict[str, ProceduralSpec] = _named(HELDOUT_FAMILIES)


def build(spec: ProceduralSpec) -> Shape:
    """The geometry of a procedural object."""
    if spec.family not in FAMILIES:
        raise SimError(f"object {spec.name!r}: unknown procedural family {spec.family!r}")
    return FAMILIES[spec.family](spec.params)


def mass_of(spec: ProceduralSpec, shape: Shape) -> float:
    return float(np.clip(shape.volume() * spec.density, 0.03, 0.8))


def write_collision_obj(hulls: list[np.ndarray], path: Path) -> Path:
    """One OBJ file with one group per convex hull (pybullet builds a compound of their hulls)."""
    lines, off = ["# convex collision parts, generated by sim_bridge.core.procedural"], 0
    for k, pts in enumerate(hulls):
        hull = trimesh.convex.convex_hull(np.asarray(pts, float))
        lines.append(f"o part_{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in hull.vertices]
        lines += [f"f {a} {b} {c}" for a, b, c in hull.faces + 1 + off]
        off += len(hull.vertices)
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)
