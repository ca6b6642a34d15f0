"""The object catalogue: YCB-like training objects and a held-out set.

Training objects are built from the published YCB dimensions (metres) and masses (kg)
(Calli et al., "The YCB object and model set", 2015), with colours and a procedural
texture pattern each, so that objects of the same shape differ in appearance. The
held-out set uses meshes shipped with ``pybullet_data`` (duck, teddy, bunny, ...): shapes
no model saw in training, for generalisation tests.

Everything is registered by name in ``CATALOGUE`` / ``HELDOUT`` (``OBJECT_SETS`` maps the
set name to the dict); tests are parametrised from these dicts.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_bridge.core import mesh as M
from workcell.errors import SimError
from workcell.records import Symmetry

# widest object a top-down antipodal grasp can take (Panda fingers open to 0.08 m)
MAX_GRASP_WIDTH = 0.076


@dataclass(frozen=True)
class CollisionPart:
    """One primitive of a compound collision shape, in the object frame."""

    kind: str  # "box" | "cylinder" | "sphere" | "hull"
    dims: tuple[float, ...]  # box: full size (3); cylinder: (radius, height); sphere: (radius,)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    pitch: float = 0.0


@dataclass(frozen=True)
class ObjectSpec:
    """One catalogue entry.

    name: catalogue name (also the class_id). kind: shape builder in SHAPES.
    size: full extents (x, y, z) of the object's box in its own frame, metres; the object
    frame is the box centre, z up when the object stands in its rest pose.
    mass: kg. colour/accent: RGB in [0, 1]; pattern: texture builder in PATTERNS.
    params: shape parameters of the builder. mesh_file/mesh_scale/mesh_rpy: held-out meshes.
    """

    name: str
    kind: str
    size: tuple[float, float, float]
    mass: float
    colour: tuple[float, float, float]
    accent: tuple[float, float, float] = (1.0, 1.0, 1.0)
    pattern: str = "plain"
    symmetry: Symmetry = Symmetry.NONE
    friction: float = 0.9
    params: dict = field(default_factory=dict)
    mesh_file: str = ""
    collision_file: str = ""
    mesh_scale: float = 1.0
    mesh_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def class_id(self) -> str:
        return self.name

    @property
    def graspable(self) -> bool:
        """Whether the top-down parallel-jaw grasp of pick_place can take it."""
        return self.params.get("graspable", True) and min(self.size[0], self.size[1]) <= MAX_GRASP_WIDTH


# --- shapes: spec -> (visual mesh centred on the box, collision parts) ---------------------


def _shape_box(s: ObjectSpec):
    return M.box(s.size), [CollisionPart("box", tuple(s.size))]


def _shape_cylinder(s: ObjectSpec):
    r, h = s.size[0] / 2.0, s.size[2]
    return M.cylinder(r, h), [CollisionPart("cylinder", (r, h))]


def _shape_sphere(s: ObjectSpec):
    r = s.size[0] / 2.0
    return M.ellipsoid((r, r, r)), [CollisionPart("sphere", (r,))]


def _shape_fruit(s: ObjectSpec):
    flat = float(s.params.get("flatten", 0.15))
    # radii so that the flattened ellipsoid has the catalogue height
    rz = s.size[2] / (2.0 - flat)
    m = M.ellipsoid((s.size[0] / 2.0, s.size[1] / 2.0, rz), flatten_bottom=flat)
    return m, [CollisionPart("hull", ())]


def _shape_bottle(s: ObjectSpec):
    """Mustard-like bottle: elliptic body, shoulder, cap."""
    sx, sy, sz = s.size
    cap_h, cap_r = 0.03, 0.012
    body_h = sz - cap_h
    prof = np.array([[1.0, 0.0], [1.0, 0.75 * body_h], [0.75, 0.9 * body_h], [0.35, body_h]])
    body = M._revolve(prof, 32)
    body.vertices[:, 0] *= sx / 2.0
    body.vertices[:, 1] *= sy / 2.0
    bot = M._disk(1.0, 0.0, False, 32)
    bot.vertices[:, 0] *= sx / 2.0
    bot.vertices[:, 1] *= sy / 2.0
    cap = M.cylinder(cap_r, cap_h, 16).transformed(np.eye(3), np.array([0.0, 0.0, body_h + cap_h / 2.0]))
    cap.uvs[:] = M.CAP_UV
    m = M.Mesh.concat([body, bot, cap])
    m.vertices[:, 2] -= sz / 2.0
    return m, [CollisionPart("hull", ())]


def _shape_mug(s: ObjectSpec):
    r_out = s.params["diameter"] / 2.0
    wall = 0.004
    h = s.size[2]
    cup = M.tube(r_out, r_out - wall, h, 0.006)
    hw = s.size[0] - 2 * r_out  # handle reach beyond the wall
    handle = M.box((hw + 0.004, 0.012, 0.6 * h)).transformed(np.eye(3), np.array([r_out + hw / 2.0 - 0.002, 0.0, 0.0]))
    handle.uvs[:] = M.CAP_UV
    m = M.Mesh.concat([cup, handle])
    lo, hi = m.extents()
    shift = -(lo + hi) / 2.0
    m.vertices += shift
    parts = [CollisionPart("cylinder", (r_out, 0.006), tuple(shift + [0, 0, -h / 2 + 0.003]))]
    n = 14
    seg = 2 * np.pi * r_out / n * 1.05
    for i in range(n):
        a = 2 * np.pi * i / n
        c = shift + [(r_out - wall / 2) * np.cos(a), (r_out - wall / 2) * np.sin(a), 0.0]
        parts.append(CollisionPart("box", (wall, seg, h), tuple(c), yaw=a))
    parts.append(CollisionPart("box", (hw, 0.012, 0.6 * h), tuple(shift + [r_out + hw / 2.0, 0.0, 0.0])))
    return m, parts


def _shape_bowl(s: ObjectSpec):
    R, h = s.size[0] / 2.0, s.size[2]
    th, foot = 0.005, float(s.params.get("foot", 0.035))
    m = M.bowl(R, h, th, foot)
    parts = [CollisionPart("cylinder", (foot + 0.01, th), (0.0, 0.0, -h / 2 + th / 2))]
    n = 16
    # wall: tilted boxes approximating the shell between the foot and the rim
    for i in range(n):
        a = 2 * np.pi * i / n
        rm = (foot + R) / 2.0
        slope = np.arctan2(R - foot, h)
        length = np.hypot(R - foot, h)
        c = (rm * np.cos(a), rm * np.sin(a), 0.0)
        parts.append(CollisionPart("box", (th, 2 * np.pi * rm / n * 1.1, length), c, yaw=a, pitch=slope))
    return m, parts


def _shape_mesh(s: ObjectSpec):
    import pybullet_data
    from scipy.spatial.transform import Rotation

    path = Path(pybullet_data.getDataPath()) / s.mesh_file
    m = M.read_obj(path, s.mesh_scale)
    R = Rotation.from_euler("xyz", s.mesh_rpy).as_matrix()
    m = m.transformed(R, np.zeros(3))
    lo, hi = m.extents()
    m.vertices -= (lo + hi) / 2.0
    return m, [CollisionPart("hull", ())]


SHAPES = {
    "box": _shape_box,
    "cylinder": _shape_cylinder,
    "sphere": _shape_sphere,
    "fruit": _shape_fruit,
    "bottle": _shape_bottle,
    "mug": _shape_mug,
    "bowl": _shape_bowl,
    "mesh": _shape_mesh,
}


# --- textures: spec -> (S, S, 3) uint8; the corner patch at CAP_UV holds the cap colour -----

TEX = 128


def _rgb(c) -> np.ndarray:
    return np.asarray(c, dtype=float) * 255.0


def _grid():
    v, u = np.mgrid[0:TEX, 0:TEX] / (TEX - 1.0)
    return u, 1.0 - v  # texture v runs upwards


def _pat_plain(s, rng):
    return np.broadcast_to(_rgb(s.colour), (TEX, TEX, 3)).copy()


def _pat_label(s, rng):
    """Base colour with a wide accent label and a few darker 'text' blocks."""
    u, v = _grid()
    img = _pat_plain(s, rng)
    lab = (v > 0.35) & (v < 0.7)
    img[lab] = _rgb(s.accent)
    for _ in range(5):
        u0, v0 = rng.uniform(0.05, 0.8), rng.uniform(0.4, 0.6)
        blk = (u > u0) & (u < u0 + rng.uniform(0.05, 0.15)) & (v > v0) & (v < v0 + 0.05)
        img[blk] = 0.4 * _rgb(s.colour)
    return img


def _pat_bands(s, rng):
    u, v = _grid()
    img = _pat_plain(s, rng)
    img[(np.floor(v * 6) % 2) == 1] = _rgb(s.accent)
    return img


def _pat_stripes(s, rng):
    u, v = _grid()
    img = _pat_plain(s, rng)
    img[(np.floor((u + v) * 8) % 2) == 1] = _rgb(s.accent)
    return img


def _pat_halves(s, rng):
    u, v = _grid()
    img = _pat_plain(s, rng)
    img[v < 0.5] = _rgb(s.accent)
    img[(v > 0.48) & (v < 0.52)] = 0.5 * _rgb(s.colour)
    return img


def _pat_checker(s, rng):
    u, v = _grid()
    img = _pat_plain(s, rng)
    img[((np.floor(u * 3) + np.floor(v * 3)) % 2) == 1] = _rgb(s.accent)
    return img


def _pat_speckle(s, rng):
    """Fruit skin: base colour with accent blotches and fine speckle."""
    img = _pat_plain(s, rng)
    u, v = _grid()
    for _ in range(6):
        cu, cv, r = rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0.08, 0.2)
        img[(u - cu) ** 2 + (v - cv) ** 2 < r * r] = 0.6 * _rgb(s.colour) + 0.4 * _rgb(s.accent)
    img *= rng.uniform(0.9, 1.05, size=(TEX, TEX, 1))
    return img


def _pat_cube(s, rng):
    """Rubik's-cube-like: a 3x3 grid of the six cube colours."""
    cols = np.array([[0.9, 0.1, 0.1], [0.1, 0.6, 0.2], [0.1, 0.3, 0.9], [1.0, 0.9, 0.1], [1.0, 0.5, 0.0], [0.95, 0.95, 0.95]])
    u, v = _grid()
    cell = (np.minimum(np.floor(u * 3), 2) * 3 + np.minimum(np.floor(v * 3), 2)).astype(int)
    pick = rng.integers(0, 6, size=9)
    img = cols[pick[cell]] * 255.0
    line = ((u * 3) % 1 < 0.06) | ((v * 3) % 1 < 0.06)
    img[line] = 20.0
    return img


PATTERNS = {
    "plain": _pat_plain,
    "label": _pat_label,
    "bands": _pat_bands,
    "stripes": _pat_stripes,
    "halves": _pat_halves,
    "checker": _pat_checker,
    "speckle": _pat_speckle,
    "cube": _pat_cube,
}


def texture_image(spec: ObjectSpec) -> np.ndarray:
    """(TEX, TEX, 3) uint8 texture of an object (deterministic in its name)."""
    if spec.pattern not in PATTERNS:
        raise SimError(f"object {spec.name!r}: unknown texture pattern {spec.pattern!r}")
    rng = np.random.default_rng(zlib.crc32(spec.name.encode()))
    img = PATTERNS[spec.pattern](spec, rng)
    cap = spec.params.get("cap", spec.accent)
    img[-12:, :12] = _rgb(cap)  # CAP_UV patch (texture v up = image bottom rows)
    return np.clip(img, 0, 255).astype(np.uint8)


def build_shape(spec: ObjectSpec) -> tuple[M.Mesh, list[CollisionPart]]:
    if spec.kind not in SHAPES:
        raise SimError(f"object {spec.name!r}: unknown shape kind {spec.kind!r}")
    return SHAPES[spec.kind](spec)


# --- the catalogue ----------------------------------------------------------------------------

_S = ObjectSpec
CATALOGUE: dict[str, ObjectSpec] = {
    s.name: s
    for s in [
        _S("cracker_box", "box", (0.060, 0.158, 0.210), 0.411, (0.80, 0.12, 0.10), (0.98, 0.85, 0.25), "label"),
        _S("sugar_box", "box", (0.038, 0.089, 0.175), 0.514, (0.96, 0.86, 0.30), (0.98, 0.98, 0.95), "bands"),
        _S("pudding_box", "box", (0.035, 0.110, 0.089), 0.187, (0.45, 0.27, 0.14), (0.95, 0.92, 0.85), "label"),
        _S("gelatin_box", "box", (0.028, 0.085, 0.073), 0.097, (0.85, 0.12, 0.25), (0.98, 0.98, 0.98), "stripes"),
        _S("potted_meat_can", "box", (0.050, 0.097, 0.082), 0.370, (0.15, 0.25, 0.65), (0.95, 0.80, 0.20), "halves"),
        _S("foam_brick", "box", (0.050, 0.075, 0.050), 0.028, (0.90, 0.25, 0.20), (0.70, 0.15, 0.12), "speckle"),
        _S("rubiks_cube", "box", (0.057, 0.057, 0.057), 0.252, (0.1, 0.1, 0.1), (0.1, 0.1, 0.1), "cube"),
        _S("tomato_soup_can", "cylinder", (0.066, 0.066, 0.101), 0.349, (0.85, 0.10, 0.10), (0.95, 0.95, 0.92), "halves",
           Symmetry.Z, params={"cap": (0.75, 0.75, 0.75)}),
        _S("chips_can", "cylinder", (0.075, 0.075, 0.250), 0.205, (0.80, 0.10, 0.12), (0.98, 0.80, 0.30), "bands",
           Symmetry.Z, params={"cap": (0.9, 0.9, 0.9)}),
        _S("master_chef_can", "cylinder", (0.102, 0.102, 0.139), 0.414, (0.15, 0.30, 0.70), (0.85, 0.70, 0.30), "label",
           Symmetry.Z, params={"cap": (0.7, 0.7, 0.7)}),
        _S("tuna_fish_can", "cylinder", (0.085, 0.085, 0.033), 0.171, (0.75, 0.78, 0.80), (0.20, 0.35, 0.75), "bands",
           Symmetry.Z, params={"cap": (0.8, 0.8, 0.82)}),
        _S("mustard_bottle", "bottle", (0.058, 0.095, 0.190), 0.603, (0.98, 0.82, 0.05), (0.85, 0.15, 0.10), "label",
           params={"cap": (0.95, 0.75, 0.0)}),
        _S("apple", "fruit", (0.075, 0.075, 0.072), 0.068, (0.80, 0.12, 0.10), (0.60, 0.75, 0.20), "speckle", Symmetry.Z),
        _S("orange", "fruit", (0.073, 0.073, 0.070), 0.047, (0.98, 0.55, 0.08), (0.90, 0.45, 0.05), "speckle", Symmetry.FULL),
        _S("lemon", "fruit", (0.068, 0.054, 0.052), 0.029, (0.98, 0.90, 0.20), (0.80, 0.85, 0.20), "speckle"),
        _S("tennis_ball", "sphere", (0.064, 0.064, 0.064), 0.058, (0.80, 0.95, 0.20), (0.95, 0.98, 0.90), "stripes",
           Symmetry.FULL),
        _S("mug", "mug", (0.117, 0.080, 0.082), 0.118, (0.80, 0.15, 0.15), (0.95, 0.95, 0.95), "bands",
           params={"diameter": 0.080, "graspable": False, "cap": (0.8, 0.15, 0.15)}),
        _S("bowl", "bowl", (0.159, 0.159, 0.053), 0.147, (0.25, 0.60, 0.30), (0.92, 0.92, 0.85), "halves", Symmetry.Z,
           params={"graspable": False, "cap": (0.25, 0.6, 0.3)}),
    ]
}

HELDOUT: dict[str, ObjectSpec] = {
    s.name: s
    for s in [
        _S("duck", "mesh", (0, 0, 0), 0.1, (1.0, 0.85, 0.2), mesh_file="duck.obj", mesh_scale=0.05, mesh_rpy=(np.pi / 2, 0, 0)),
        _S("teddy", "mesh", (0, 0, 0), 0.1, (0.65, 0.42, 0.25), mesh_file="teddy2_VHACD_CHs.obj", mesh_scale=0.1),
        _S("bunny", "mesh", (0, 0, 0), 0.1, (0.85, 0.80, 0.75), mesh_file="bunny.obj", mesh_scale=0.06, mesh_rpy=(np.pi / 2, 0, 0)),
        _S("soccer_ball", "mesh", (0, 0, 0), 0.08, (0.95, 0.95, 0.95), mesh_file="soccerball.obj", mesh_scale=0.065,
           symmetry=Symmetry.FULL),
        _S("torus", "mesh", (0, 0, 0), 0.08, (0.30, 0.55, 0.85), mesh_file="torus/torus_textured.obj", mesh_scale=0.06,
           mesh_rpy=(np.pi / 2, 0, 0), symmetry=Symmetry.Z),
        _S("pb_mug", "mesh", (0, 0, 0), 0.12, (0.20, 0.45, 0.80), mesh_file="objects/mug.obj"),
        _S("random_000", "mesh", (0, 0, 0), 0.1, (0.55, 0.30, 0.70), mesh_file="random_urdfs/000/000.obj", mesh_scale=0.015),
        _S("random_001", "mesh", (0, 0, 0), 0.1, (0.30, 0.70, 0.60), mesh_file="random_urdfs/001/001.obj", mesh_scale=0.015),
        _S("random_002", "mesh", (0, 0, 0), 0.1, (0.85, 0.45, 0.55), mesh_file="random_urdfs/002/002.obj", mesh_scale=0.015),
    ]
}

OBJECT_SETS: dict[str, dict[str, ObjectSpec]] = {"train": CATALOGUE, "heldout": HELDOUT}


def object_set(name: str) -> dict[str, ObjectSpec]:
    if name not in OBJECT_SETS:
        raise SimError(f"unknown object set {name!r}; known: {', '.join(OBJECT_SETS)}")
    return OBJECT_SETS[name]


def lookup(name: str) -> ObjectSpec:
    """The spec of a catalogue or held-out object by name."""
    for objs in OBJECT_SETS.values():
        if name in objs:
            return objs[name]
    known = ", ".join(sorted(n for objs in OBJECT_SETS.values() for n in objs))
    raise SimError(f"unknown object {name!r}; known objects: {known}")


def symmetry_of(name: str) -> Symmetry:
    """The rotational symmetry of a catalogue or held-out object (SimError if unknown). Registered as the
    simulator's entry point of group ``workcell.object_symmetry``: bag evaluation scores the pose of the
    simulator's ground-truth objects with it, without importing the simulator by name."""
    return Symmetry(lookup(name).symmetry)
