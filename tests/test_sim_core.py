"""sim_bridge.core: determinism, depth geometry, catalogue, camera presets, errors.

Real pybullet in DIRECT mode; small images where the property does not depend on size."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.core import CATALOGUE, HELDOUT, CameraConfig, SimConfig, Workcell
from sim_bridge.core.camera import parse_resolution, scaled_intrinsics
from sim_bridge.core.catalogue import texture_image
from workcell.errors import ConfigError, SimError
from workcell.geometry import deproject_depth, transform_points
from workcell.records import Symmetry


@pytest.fixture(scope="module")
def wc():
    with Workcell(SimConfig(seed=0)) as w:
        yield w


def _render_twice(seed: int) -> tuple:
    with Workcell(SimConfig(seed=3, camera=CameraConfig.d435(320, 240))) as w:
        w.reset(seed=seed, n_objects=4)
        a = w.render()
        w.step(24)
        b = w.render()
        return a, b, [o.pose.position for o in w.objects()]


def test_same_seed_gives_bit_identical_images():
    a1, b1, p1 = _render_twice(11)
    a2, b2, p2 = _render_twice(11)
    for x, y in ((a1, a2), (b1, b2)):
        assert np.array_equal(x.frame.rgb, y.frame.rgb)
        assert np.array_equal(x.frame.depth, y.frame.depth)
        assert np.array_equal(x.instance_mask, y.instance_mask)
    assert all(np.array_equal(u, v) for u, v in zip(p1, p2))
    # the noise is drawn fresh per frame, and it is really there
    assert not np.array_equal(a1.frame.rgb, b1.frame.rgb)
    assert np.any(a1.frame.depth != a1.depth_clean)
    # depth is quantised to 1 mm, 0 = no return, float32 metres
    d = a1.frame.depth
    assert d.dtype == np.float32 and (d == 0).any()
    assert np.allclose(d[d > 0] * 1000.0, np.rint(d[d > 0] * 1000.0), atol=1e-3)


def test_other_seed_gives_other_scene(wc):
    a = wc.reset(seed=1, n_objects=4)
    b = wc.reset(seed=2, n_objects=4)
    assert [o.name for o in a] != [o.name for o in b] or not np.allclose(a[0].pose.position, b[0].pose.position)
    again = wc.reset(seed=1, n_objects=4)  # after another scene in the same process: the same scene
    assert [o.name for o in again] == [o.name for o in a]
    assert all(np.array_equal(x.pose.position, y.pose.position) for x, y in zip(a, again))


def test_same_scene_after_other_scenes_and_a_fresh_client():
    """A scene depends only on its seed: also after other scenes, and across the fresh
    pybullet client the EGL path starts every egl_reconnect_every resets."""
    with Workcell(SimConfig(camera=CameraConfig.d435(96, 72), egl_reconnect_every=2)) as w:
        w.reset(seed=21, n_objects=3)
        a = w.render()
        for seed in (22, 23, 24):
            w.reset(seed=seed, n_objects=3)
        w.reset(seed=21, n_objects=3)
        b = w.render()
    assert np.array_equal(a.frame.rgb, b.frame.rgb) and np.array_equal(a.frame.depth, b.frame.depth)
    assert np.array_equal(a.instance_mask, b.instance_mask)


def test_depth_deprojects_onto_object_surfaces_at_1m(wc):
    """Median distance of deprojected object pixels to the ground-truth surface < 5 mm."""
    from scipy.spatial import cKDTree

    cam = CameraConfig.d435().look_at((0.75, 0.0, 0.65), (0.0, 0.0, 0.05))  # ~1 m from the objects
    errs = []
    for seed in (5, 6):
        objs = wc.reset(seed=seed, n_objects=4)
        shot = wc.render(camera=cam, noise=False)
        pts, idx = deproject_depth(shot.frame.depth, shot.frame.camera)
        world = transform_points(shot.frame.T_world_camera, pts)
        labels = shot.instance_mask.reshape(-1)[idx]
        for o in objs:
            sel = labels == o.mask_id
            if sel.sum() < 50:
                continue
            dist = np.linalg.norm(world[sel] - o.pose.position, axis=1)
            assert np.median(dist) < 1.5 and 0.8 < np.median(np.linalg.norm(pts[sel], axis=1)) < 1.3
            tree = cKDTree(wc.surface_points(o.name, 20000))
            errs.append(np.median(tree.query(world[sel])[0]))
    assert len(errs) >= 5
    assert float(np.median(errs)) < 0.005, errs
    assert max(errs) < 0.008, errs


def test_render_gt_masks_and_frame(wc):
    objs = wc.reset(seed=3, n_objects=3)
    shot = wc.render(camera=CameraConfig.d435(128, 128))
    f = shot.frame
    assert f.rgb.shape == (128, 128, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (128, 128) and shot.instance_mask.dtype == np.uint16
    assert set(np.unique(shot.instance_mask)) <= {0} | {o.mask_id for o in objs}
    assert shot.robot_mask.any() and not (shot.robot_mask & (shot.instance_mask > 0)).any()
    assert f.T_world_camera.shape == (4, 4)
    # optical frame: Z forward (towards the table centre), Y down (world z component < 0)
    assert f.T_world_camera[2, 2] < 0 and f.T_world_camera[2, 1] < 0


def test_hand_camera_moves_with_the_arm(wc):
    wc.reset(seed=4, n_objects=2)
    cam = CameraConfig.d435(128, 128).on_hand()
    T0 = wc.render(camera=cam).frame.T_world_camera
    q = wc.robot.arm_q()
    q[0] += 0.3
    wc.robot.set_arm(q)
    wc.step(120)
    T1 = wc.render(camera=cam).frame.T_world_camera
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) > 0.05


def test_surface_points_cover_whole_object(wc):
    wc.reset(seed=0, names=["cracker_box", "mug"])
    o = wc.object("cracker_box")
    pts = wc.surface_points("cracker_box", 4096)
    local = (pts - o.pose.position) @ o.pose.matrix()[:3, :3]
    assert np.allclose(np.abs(local).max(axis=0), o.size / 2, atol=2e-3)
    # all six faces are sampled (also the bottom the camera never sees)
    for ax in range(3):
        assert (local[:, ax] < -o.size[ax] / 2 + 1e-3).any() and (local[:, ax] > o.size[ax] / 2 - 1e-3).any()


def test_catalogue_is_ycb_like():
    assert len(CATALOGUE) >= 14 and len(HELDOUT) >= 5
    assert not set(CATALOGUE) & set(HELDOUT)
    kinds = {s.kind for s in CATALOGUE.values()}
    assert {"box", "cylinder", "fruit", "mug", "bowl"} <= kinds
    for s in CATALOGUE.values():
        assert all(0.02 < x < 0.3 for x in s.size) and 0.01 < s.mass < 1.0
        assert isinstance(s.symmetry, Symmetry)
    # same-shape objects look different
    boxes = [texture_image(s) for s in CATALOGUE.values() if s.kind == "box"]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert np.abs(boxes[i].astype(int) - boxes[j].astype(int)).mean() > 10


@pytest.mark.parametrize("name", sorted(CATALOGUE) + sorted(HELDOUT))
def test_every_object_spawns_rests_and_is_seen(wc, name):
    objs = wc.reset(seed=1, names=[name])
    (o,) = objs
    # resting on the table: the lowest surface point touches it, nothing sinks in
    zmin = wc.surface_points(name, 4000)[:, 2].min()
    assert -0.004 < zmin < 0.006, (name, zmin)
    if name in CATALOGUE:  # catalogue objects settle upright in their rest pose
        assert o.pose.matrix()[2, 2] > 0.95
    shot = wc.render(camera=CameraConfig.d435(160, 120), noise=False)
    assert (shot.instance_mask == o.mask_id).sum() > 20


def test_camera_presets_and_intrinsics():
    c = CameraConfig.d435()
    assert (c.width, c.height) == (640, 480) and abs(c.fx - 615.0) < 1e-9
    for res in ("424x240", "320x240", "128x128"):
        w, h = parse_resolution(res)
        fx, fy, cx, cy = scaled_intrinsics("d435", w, h)
        assert fx == fy and cx == (w - 1) / 2 and cy == (h - 1) / 2
    assert abs(scaled_intrinsics("d435", 320, 240)[0] - 307.5) < 1e-9
    assert CameraConfig.d415(424, 240).width == 424
    with pytest.raises(ConfigError):
        parse_resolution("big")
    with pytest.raises(ConfigError):
        CameraConfig.preset("d999", "640x480")


def test_bad_requests_raise_project_errors(wc):
    with pytest.raises(SimError):
        wc.reset(seed=0, names=["no_such_object"])
    with pytest.raises(SimError):
        wc.reset(seed=0, n_objects=40)
    wc.reset(seed=0, n_objects=2)
    with pytest.raises(SimError):
        wc.surface_points("no_such_object", 10)
    with pytest.raises(ConfigError):
        Workcell(SimConfig(renderer="vulkan"))


def test_one_egl_workcell_per_process(wc):
    """pybullet's EGL plugin shares one display per process: a second Workcell gets the
    tiny renderer ("auto") or a clear error ("egl"), and the first keeps rendering."""
    if wc.renderer_name != "egl":
        pytest.skip("the EGL renderer is not available here")
    with Workcell(SimConfig(camera=CameraConfig.d435(64, 48))) as other:
        assert other.renderer_name == "tiny"
    with pytest.raises(SimError, match="EGL"):
        Workcell(SimConfig(renderer="egl"))
    wc.reset(seed=0, n_objects=2)
    assert wc.render(camera=CameraConfig.d435(64, 48)).frame.rgb.any()


def test_egl_shadow_map_switch_only_changes_shading(wc):
    """The EGL plugin's 4096x4096 shadow map (about half the CPU of a llvmpipe frame) is kept by
    the core library's default (the datasets' look) and can be switched off (the node's default):
    the same geometry and masks, only the shading differs."""
    import pkgutil

    from sim_bridge.core.egl_shadows import set_shadow_map

    if wc.renderer_name != "egl":
        pytest.skip("the EGL renderer is not available here")
    assert wc.egl_shadows == "on"
    path = pkgutil.get_loader("eglRenderer").get_filename()
    wc.reset(seed=5, n_objects=3)
    cam = CameraConfig.d435(160, 120)
    reuse = wc.cfg.reuse_static_renders
    wc.cfg.reuse_static_renders = False
    try:
        assert set_shadow_map(path, False)[0]
        off = wc.render_raw(cam)
        assert set_shadow_map(path, True) == (True, "on")
        on = wc.render_raw(cam)
    finally:
        assert set_shadow_map(path, True)[0]
        wc.cfg.reuse_static_renders = reuse
    assert np.array_equal(off[2], on[2])  # segmentation
    assert np.mean(off[1] != on[1]) < 0.01  # depth: at most a few silhouette pixels
    assert not np.array_equal(off[0], on[0])  # shading differs


def test_egl_shadow_switch_refuses_what_it_cannot_check(tmp_path):
    from sim_bridge.core.egl_shadows import set_shadow_map

    junk = tmp_path / "junk.so"
    junk.write_bytes(b"not an ELF file")
    done, why = set_shadow_map(str(junk), False)
    assert not done and "useShadowMap" in why
    done, why = set_shadow_map(str(tmp_path / "missing.so"), False)
    assert not done and "cannot read" in why


def test_colour_noise_pair_table_equals_the_plain_table():
    """apply_color_noise looks the gain up on byte pairs; same result as per byte, for
    even and odd sizes."""
    from sim_bridge.core.noise import NoiseConfig, _color_table, _window, apply_color_noise

    cfg = NoiseConfig()
    for shape in ((48, 64, 3), (5, 7, 3)):
        rgb = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
        got = apply_color_noise(rgb, cfg, np.random.default_rng(2))
        rng = np.random.default_rng(2)
        gain = 1.0 + cfg.gain_sigma * float(rng.standard_normal())
        ref = np.clip(np.rint(np.arange(256) * gain), 0, 255).astype(np.int16)[rgb]
        ref += _window(_color_table(cfg.color_sigma), shape, rng)
        assert np.array_equal(got, np.clip(ref, 0, 255).astype(np.uint8))


def _arm_over_table(meshes: str, seed: int = 2_000_003):
    """A clean 160x120 render (tiny renderer, so that the module's EGL workcell can stay
    open) of a scene with the whole arm in view, reaching over the table."""
    cam = CameraConfig.d435(160, 120).look_at([0.6, 0.9, 0.8], [-0.35, 0.0, 0.35])
    with Workcell(SimConfig(camera=cam, renderer="tiny", robot_meshes=meshes)) as w:
        w.reset(seed=seed, n_objects=3)
        w.robot.reset(w.robot.ik([0.05, 0.1, 0.15], [1.0, 0.0, 0.0, 0.0]))
        return w.render(noise=False)


def test_decimated_robot_meshes_are_deterministic_and_look_like_the_visual_ones(tmp_path):
    """robot_meshes="decimated": the visual OBJs simplified to about a fifth, every material
    group kept, the same bytes on every build, and images close to the detailed meshes' (much
    closer than the collision meshes'), with bit-identical renders for the same seed."""
    from pathlib import Path

    from sim_bridge.core.panda_meshes import VISUAL_MESHES, _decimated_objs, decimated_urdf, triangle_counts

    a = Path(decimated_urdf(tmp_path / "a"))
    _decimated_objs.cache_clear()  # rebuild from scratch: the same bytes
    b = Path(decimated_urdf(tmp_path / "b"))
    for name in VISUAL_MESHES:
        ta = (a.parent / "panda_decimated" / f"{name}.obj").read_text()
        assert ta == (b.parent / "panda_decimated" / f"{name}.obj").read_text()
        orig = Path(decimated_urdf.__globals__["_root"]()) / "meshes" / "visual" / f"{name}.obj"
        used = [ln.split()[1] for ln in ta.splitlines() if ln.startswith("usemtl ")]
        assert used == [ln.split()[1] for ln in orig.read_text().splitlines() if ln.startswith("usemtl ")]
    assert str(a.parent / "panda_decimated") in a.read_text() and "package://" not in a.read_text()
    before, after = triangle_counts()
    assert before > 100_000 and 0.15 * before < after < 0.25 * before

    vis, dec, col = (_arm_over_table(m) for m in ("visual", "decimated", "collision"))
    assert np.array_equal(dec.frame.rgb, _arm_over_table("decimated").frame.rgb)

    def iou(x, y):
        return (x.robot_mask & y.robot_mask).sum() / (x.robot_mask | y.robot_mask).sum()

    def colour_diff(x, y):  # mean |RGB difference| on the robot's pixels
        m = x.robot_mask | y.robot_mask
        return np.abs(x.frame.rgb.astype(int) - y.frame.rgb.astype(int))[m].mean()

    assert vis.robot_mask.sum() > 1500  # the arm is in view
    assert iou(vis, dec) > 0.98 and iou(vis, dec) > iou(vis, col)
    assert colour_diff(vis, dec) < 6.0 and colour_diff(vis, dec) < 0.5 * colour_diff(vis, col)
    both = vis.robot_mask & dec.robot_mask
    assert np.median(np.abs(vis.depth_clean - dec.depth_clean)[both]) < 0.002
    assert (vis.instance_mask == dec.instance_mask).mean() > 0.99
