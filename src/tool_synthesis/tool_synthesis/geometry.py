"""Tools as meshes: sticks and hooks built as one closed strip, the template the decoder deforms, footprints.

Tool frame: the robot holds the tool at the origin, the handle runs along +y, x is to the right and z up.
Every tool is a *strip*: a centreline polyline swept with a rectangular cross-section (width across, the
fixed thickness in z). A stick's centreline is straight; a hook's turns once, at the end of the handle,
by its hook angle, with a mitred corner so that the L (or barb) outline is exact. All strips share one
topology (``n_seg`` segments, four vertices per station, two end caps), which is the topology of the
decoder's template: a straight stick of the same segment count. Every such mesh is closed and
consistently oriented (outward normals) for any vertex positions that do not fold it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from workcell.errors import InputError

STICK, HOOK = "stick", "hook"


@dataclass(frozen=True)
class ToolParams:
    """One tool.

    kind: stick | hook. length: handle length from the grip (m). width: across the handle and hook (m).
    hook_length: length of the hook part beyond the handle's centreline end (m; 0 for a stick).
    hook_angle_deg: interior angle between handle and hook, signed: + the hook points right (+x),
    - left; |90| is an L, under 90 a barb pointing back to the grip, over 90 a hook pointing forward.
    thickness: z extent (m). color: RGB in [0, 1] of the tool's body (the grip band is darker).
    """

    kind: str
    length: float
    width: float
    hook_length: float = 0.0
    hook_angle_deg: float = 0.0
    thickness: float = 0.05
    color: tuple[float, float, float] = (0.8, 0.5, 0.2)

    def to_vector(self) -> np.ndarray:
        """(kind 0/1, length, width, hook_length, hook_angle_deg, thickness, r, g, b) for storage."""
        return np.array(
            [
                float(self.kind == HOOK),
                self.length,
                self.width,
                self.hook_length,
                self.hook_angle_deg,
                self.thickness,
                *self.color,
            ],
            dtype=np.float64,
        )

    @staticmethod
    def from_vector(v: np.ndarray) -> ToolParams:
        v = np.asarray(v, dtype=np.float64)
        return ToolParams(
            kind=HOOK if v[0] > 0.5 else STICK,
            length=float(v[1]),
            width=float(v[2]),
            hook_length=float(v[3]),
            hook_angle_deg=float(v[4]),
            thickness=float(v[5]),
            color=(float(v[6]), float(v[7]), float(v[8])),
        )

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: vertices (V, 3) float, faces (F, 3) int (counter-clockwise seen from outside)."""

    vertices: np.ndarray
    faces: np.ndarray


def _centreline(p: ToolParams) -> np.ndarray:
    """Corner points of the centreline polyline: (2, 2) for a stick, (3, 2) for a hook."""
    end = np.array([0.0, p.length])
    if p.kind != HOOK or p.hook_length <= 0:
        return np.stack([np.zeros(2), end])
    a = np.deg2rad(abs(p.hook_angle_deg))
    side = 1.0 if p.hook_angle_deg >= 0 else -1.0
    direction = np.array([side * np.sin(a), -np.cos(a)])  # the handle direction (0, 1) turned by 180 - angle
    return np.stack([np.zeros(2), end, end + p.hook_length * direction])


def _stations(corners: np.ndarray, n_seg: int, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Station points along the polyline and each station's offset vector to the left edge (unit half-width).

    Segments are shared between the pieces by length (at least one per piece); a corner is a station
    whose offset is the mitre (the bisector of the two left normals, lengthened to keep the width).
    The stations next to a corner keep out of its inner setback (half the width times the tangent of
    half the turn), so no segment folds over the inner corner.
    """
    pieces = np.diff(corners, axis=0)
    lengths = np.linalg.norm(pieces, axis=1)
    normals = [np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12) for d in pieces]  # left normals
    if len(pieces) == 1:
        counts = [n_seg]
        setback = 0.0
    else:
        first = int(np.clip(round(n_seg * lengths[0] / lengths.sum()), 1, n_seg - 1))
        counts = [first, n_seg - first]
        cos_turn = float(np.clip(np.dot(pieces[0], pieces[1]) / (lengths[0] * lengths[1]), -1, 1))
        setback = 0.5 * width * np.tan(np.arccos(cos_turn) / 2) * 1.05
    points, offsets = [], []
    for k, (start, piece, count, length) in enumerate(zip(corners[:-1], pieces, counts, lengths)):
        unit = piece / max(length, 1e-12)
        if k == 0:  # the handle: evenly from the grip up to the setback before the corner (if any)
            gap = min(max(length / count, setback), 0.9 * length) if len(pieces) > 1 else length / count
            along = np.linspace(0.0, length - gap, count)
        else:  # after the corner: the corner, then evenly from the setback on
            gap = min(max(length / count, setback), 0.9 * length)
            along = np.concatenate([[0.0], np.linspace(gap, length, count, endpoint=False)[: count - 1]])
            if count > 1:
                along[1:] = gap + (length - gap) * np.arange(count - 1) / max(count - 1, 1)
        for i, t in enumerate(along):
            points.append(start + unit * t)
            if i == 0 and k > 0:
                bis = normals[k - 1] + normals[k]
                norm = np.linalg.norm(bis)
                cos_half = max(norm / 2.0, 0.2)  # |n1 + n2| / 2 = cos(turn / 2); bounded for sharp barbs
                offsets.append(bis / max(norm, 1e-12) / cos_half)
            else:
                offsets.append(normals[k])
    points.append(corners[-1])
    offsets.append(normals[-1])
    return np.array(points), np.array(offsets)


def strip_faces(n_seg: int) -> np.ndarray:
    """Faces of the strip topology: n_seg segments x 8 side triangles + 2 x 2 cap triangles.

    Station k has vertices 4k + (0 left-top, 1 right-top, 2 right-bottom, 3 left-bottom).
    """
    faces = []
    for k in range(n_seg):
        a, b = 4 * k, 4 * (k + 1)
        lt, rt, rb, lb = a, a + 1, a + 2, a + 3
        lt2, rt2, rb2, lb2 = b, b + 1, b + 2, b + 3
        faces += [
            (lt, rt, rt2),
            (lt, rt2, lt2),  # top (+z)
            (rb, lb, lb2),
            (rb, lb2, rb2),  # bottom (-z)
            (rt, rb, rb2),
            (rt, rb2, rt2),  # right side
            (lb, lt, lt2),
            (lb, lt2, lb2),  # left side
        ]
    last = 4 * n_seg
    faces += [(0, 3, 2), (0, 2, 1)]  # back cap (at the grip, facing -y)
    faces += [(last, last + 1, last + 2), (last, last + 2, last + 3)]  # front cap
    return np.array(faces, dtype=np.int64)


def tool_mesh(p: ToolParams, n_seg: int = 16) -> Mesh:
    """The closed strip mesh of a tool (tool frame, metres)."""
    if p.length <= 0 or p.width <= 0 or p.thickness <= 0:
        raise InputError(f"tool dimensions must be positive, got {p}")
    points, offsets = _stations(_centreline(p), n_seg, p.width)
    half_w, half_t = p.width / 2.0, p.thickness / 2.0
    verts = []
    for q, o in zip(points, offsets):
        left, right = q + half_w * o, q - half_w * o
        verts += [(*left, half_t), (*right, half_t), (*right, -half_t), (*left, -half_t)]
    return Mesh(np.array(verts, dtype=np.float64), strip_faces(n_seg))


def template_mesh(n_seg: int = 16, length: float = 0.6, width: float = 0.1, thickness: float = 0.05) -> Mesh:
    """The decoder's template: a straight stick with the strip topology."""
    return tool_mesh(ToolParams(STICK, length, width, thickness=thickness), n_seg)


def footprint_triangles(mesh: Mesh) -> np.ndarray:
    """The top-down footprint of a closed mesh as 2D triangles (T, 3, 2).

    The projection of a closed surface onto the table is covered exactly by its faces that look up
    (and again by those that look down), so the up-facing faces' projections are the footprint.
    Degenerate projections (area below 1e-10 m^2) are left out.
    """
    tri = mesh.vertices[mesh.faces][:, :, :2]  # (F, 3, 2)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # 2 x signed area; > 0 for up-facing faces
    return tri[cross > 2e-10]


def mesh_problems(mesh: Mesh) -> list[str]:
    """Why a mesh is not a valid closed surface (empty list = valid).

    Checks: finite vertices; no degenerate faces; every edge shared by exactly two faces in opposite
    directions (closed, consistently oriented, manifold); positive enclosed volume (outward normals).
    """
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    problems = []
    if not np.isfinite(v).all():
        problems.append("non-finite vertices")
        return problems
    if f.min() < 0 or f.max() >= len(v):
        problems.append("face indices out of range")
        return problems
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if (area2 < 1e-12).any():
        problems.append(f"{int((area2 < 1e-12).sum())} degenerate faces")
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    keys = {tuple(e) for e in directed.tolist()}
    if len(keys) != len(directed):
        problems.append("an edge is used twice in the same direction (inconsistent orientation or non-manifold)")
    missing = sum(1 for a, b in keys if (b, a) not in keys)
    if missing:
        problems.append(f"{missing} edges have no opposite half-edge (the surface is open)")
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
    if volume <= 0:
        problems.append(f"enclosed volume {volume:.3g} is not positive (normals point inwards)")
    return problems
