"""tool_synthesis: the soft rasteriser's gradients, valid decoded meshes, the reaching trial on hand-made cases,
the dataset's contract, a shrunk model whose losses fall, imagination, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tool_synthesis.config import preset
from tool_synthesis.dataset import ToolsDataConfig, clear_of_boundary, generate_split, load_split, make_instance
from tool_synthesis.feasibility import check, check_footprint
from tool_synthesis.geometry import HOOK, STICK, Mesh, ToolParams, footprint_triangles, mesh_problems, tool_mesh
from tool_synthesis.imagine import Imaginer, check_task_image, imagine_latents
from tool_synthesis.model import ToolSynthesisModel
from tool_synthesis.render import OrthoCamera, camera_matrices, project, soft_silhouette, soft_silhouette_dense
from tool_synthesis.scenarios import SCENARIOS, Task, task_image
from workcell.errors import InputError

REPO = Path(__file__).resolve().parents[1]
SMALL = ToolsDataConfig(task_res=32, tool_res=32, mesh_segments=4)


# --- renderer -------------------------------------------------------------------------------------------
def _tri_verts() -> tuple[torch.Tensor, torch.Tensor]:
    v = torch.tensor([[[-0.5, -0.4], [0.6, -0.3], [0.1, 0.5], [0.7, 0.6]]], dtype=torch.float64)
    f = torch.tensor([[0, 1, 2], [1, 3, 2]])
    return v, f


def test_soft_silhouette_gradient_matches_finite_differences() -> None:
    v, f = _tri_verts()
    weights = torch.rand(1, 16, 16, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    def loss(x: torch.Tensor) -> torch.Tensor:
        return (soft_silhouette(x, f, 16, sigma=2e-3) * weights).sum()

    x = v.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(loss(x), x)
    eps = 1e-6
    for i, k in [(0, 0), (1, 1), (2, 0), (3, 1), (2, 1)]:
        xp, xm = v.clone(), v.clone()
        xp[0, i, k] += eps
        xm[0, i, k] -= eps
        fd = (loss(xp) - loss(xm)) / (2 * eps)
        assert abs(float(fd) - float(g[0, i, k])) < 1e-5 * max(1.0, abs(float(fd))), (
            i,
            k,
            float(fd),
            float(g[0, i, k]),
        )
    assert g.abs().sum() > 0


def test_windowed_silhouette_equals_the_dense_sum() -> None:
    m = tool_mesh(ToolParams(HOOK, 0.7, 0.1, 0.25, 90), 8)
    axes, centers = camera_matrices([OrthoCamera(20, 50), OrthoCamera(-30, 70)], torch.float64)
    v = project(torch.tensor(np.stack([m.vertices] * 2)), axes, centers)[..., :2]
    f = torch.tensor(m.faces)
    a, b = soft_silhouette(v, f, 32), soft_silhouette_dense(v, f, 32)
    assert (a - b).abs().max() < 2e-3
    assert a.sum() > 10  # the tool covers pixels


def test_soft_silhouette_agrees_with_the_hard_render() -> None:
    from tool_synthesis.render import shaded_image

    m = tool_mesh(ToolParams(STICK, 0.8, 0.15), 8)
    cam = OrthoCamera(10, 60)
    _, hard = shaded_image(m.vertices, m.faces, cam, 64, (0.5, 0.5, 0.5))
    axes, centers = camera_matrices([cam], torch.float64)
    soft = soft_silhouette(project(torch.tensor(m.vertices)[None], axes, centers)[..., :2], torch.tensor(m.faces), 64)[
        0
    ]
    s, h = soft.numpy() > 0.5, hard > 0
    assert (s & h).sum() / (s | h).sum() > 0.8


# --- meshes -------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "tool",
    [
        ToolParams(STICK, 0.5, 0.05),
        ToolParams(HOOK, 0.8, 0.1, 0.3, 90),
        ToolParams(HOOK, 0.6, 0.15, 0.2, -60),
        ToolParams(HOOK, 0.9, 0.04, 0.35, -120),
    ],
)
def test_tool_meshes_are_closed_and_oriented(tool: ToolParams) -> None:
    import trimesh

    m = tool_mesh(tool, 16)
    assert mesh_problems(m) == []
    t = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert t.is_watertight and t.is_winding_consistent and t.volume > 0
    # a straight piece's volume is length x width x thickness
    if tool.kind == STICK:
        assert t.volume == pytest.approx(tool.length * tool.width * tool.thickness, rel=1e-9)


def test_decoded_meshes_stay_closed_for_any_latent() -> None:
    import trimesh

    torch.manual_seed(0)
    model = ToolSynthesisModel(preset("test").model)
    torch.nn.init.normal_(model.decoder.out.weight, std=0.02)  # a decoder that moves the vertices
    z = torch.randn(8, model.cfg.z_tool)
    verts = model.decode(z).detach().double().numpy()
    faces = model.faces.numpy()
    assert not np.allclose(verts[0], model.decoder.template.numpy())
    for v in verts:
        m = Mesh(v, faces)
        assert mesh_problems(m) == []
        assert trimesh.Trimesh(v, faces, process=False).is_watertight


def test_mesh_problems_finds_an_open_or_inverted_mesh() -> None:
    m = tool_mesh(ToolParams(STICK, 0.5, 0.05), 4)
    assert any("open" in p for p in mesh_problems(Mesh(m.vertices, m.faces[:-2])))
    assert any("volume" in p for p in mesh_problems(Mesh(m.vertices, m.faces[:, ::-1])))


# --- the reaching trial -----------------------------------------------------------------------------
def _open_task(y: float) -> Task:
    return Task("A", (0.0, y), np.zeros((0, 4)))


def test_a_long_stick_reaches_and_a_short_one_does_not() -> None:
    task = _open_task(0.6)
    assert check(tool_mesh(ToolParams(STICK, 0.8, 0.05), 1), task).success
    assert not check(tool_mesh(ToolParams(STICK, 0.4, 0.05), 1), task).success
    # tilted up to 60 degrees a stick still reaches a target off to the side
    r = check(tool_mesh(ToolParams(STICK, 0.9, 0.05), 1), Task("A", (0.35, 0.6), np.zeros((0, 4))))
    assert r.success


def test_a_thin_stick_passes_a_gap_and_a_wide_one_does_not() -> None:
    wall = np.array([[-0.7, 0.3, -0.05, 0.4], [0.05, 0.3, 0.7, 0.4]])  # a 10 cm gap
    task = Task("B", (0.0, 0.6), wall)
    assert check(tool_mesh(ToolParams(STICK, 0.8, 0.06), 1), task).success
    assert not check(tool_mesh(ToolParams(STICK, 0.8, 0.14), 1), task).success


def test_a_hook_reaches_around_an_obstacle_and_a_stick_does_not() -> None:
    # a block right under the target, running to the left side line: only the right side is open
    block = np.array([[-0.7, 0.2, 0.15, 0.62]])
    task = Task("D", (0.0, 0.7), block)
    hook_left = ToolParams(HOOK, 0.72, 0.06, 0.3, -90)  # comes up on the right, hooks left
    hook_right = ToolParams(HOOK, 0.72, 0.06, 0.3, 90)
    r = check(tool_mesh(hook_left, 2), task)
    assert r.success
    assert not check(tool_mesh(hook_right, 2), task).success
    assert not check(tool_mesh(ToolParams(STICK, 1.0, 0.06), 1), task).success
    # the successful pose really is collision free and behind the boundary
    a = np.deg2rad(r.angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    posed = footprint_triangles(tool_mesh(hook_left, 2)) @ rot.T + np.array(r.translation)
    assert posed[..., 1].min() <= 0.0
    inside = (
        (posed[..., 0] > block[0, 0])
        & (posed[..., 0] < block[0, 2])
        & (posed[..., 1] > block[0, 1])
        & (posed[..., 1] < block[0, 3])
    )
    assert not inside.any()


def test_the_trial_gives_the_same_answer_on_fine_and_coarse_meshes() -> None:
    rng = np.random.default_rng(3)
    from tool_synthesis.scenarios import ToolPrior

    prior = ToolPrior()
    for name in SCENARIOS:
        for _ in range(4):
            task = SCENARIOS[name].sample(rng)
            tool = SCENARIOS[name].propose(task, rng, prior)
            coarse = check(tool_mesh(tool, 2 if tool.kind == HOOK else 1), task).success
            assert check(tool_mesh(tool, 16), task).success == coarse
    assert not check_footprint(np.zeros((0, 3, 2)), _open_task(0.5)).success


# --- dataset --------------------------------------------------------------------------------------------
def test_instances_are_deterministic_balanced_and_labelled_by_the_trial() -> None:
    a, b = make_instance(7, 3, "train", SMALL), make_instance(7, 3, "train", SMALL)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    labels, types = [], []
    for i in range(8):
        d = make_instance(100 + i, i, "train", SMALL)
        task = Task.from_vector(str(d["scenario"]), d["task"])
        tool = ToolParams.from_vector(d["tool"])
        assert check(tool_mesh(tool, 2), task).success == bool(d["label"])
        assert clear_of_boundary(tool, task, SMALL, bool(d["label"]))  # no instance within the margin
        assert d["task_image"].shape == (32, 32, 3) and d["tool_rgb"].shape == (2, 32, 32, 3)
        assert ((d["tool_sil"] > 0) & (d["tool_rgb"].min(-1) < 250)).any()
        labels.append(int(d["label"]))
        types.append(str(d["scenario"]))
    assert sorted(set(types)) == ["A", "B", "C", "D"] and sum(labels) == 4  # E is held out of training
    t = make_instance(2_000_004, 4, "test", SMALL)
    assert str(t["scenario"]) == "E"
    task = Task.from_vector("E", t["task"])
    passes = [check(tool_mesh(ToolParams.from_vector(v), 2), task).success for v in t["kit_tools"]]
    assert sum(passes) == 1 and passes[int(t["kit_suitable"])]


def test_the_margin_refuses_a_tool_at_the_boundary() -> None:
    task = _open_task(0.6)
    cfg = ToolsDataConfig()
    assert clear_of_boundary(ToolParams(STICK, 0.8, 0.05), task, cfg, True)
    assert not clear_of_boundary(ToolParams(STICK, 0.61, 0.05), task, cfg, True)  # 1 cm more than needed
    assert not clear_of_boundary(ToolParams(STICK, 0.59, 0.05), task, cfg, False)
    assert clear_of_boundary(ToolParams(STICK, 0.4, 0.05), task, cfg, False)


def test_task_image_shows_target_obstacles_and_boundary() -> None:
    img = task_image(Task("B", (0.0, 0.8), np.array([[-0.7, 0.3, -0.05, 0.4]])), 64)
    r, g, b = (img[..., i].astype(int) for i in range(3))
    assert ((g > 150) & (r < 100)).any() and ((b > 150) & (r < 100)).any() and ((r > 150) & (g < 100)).any()


# --- model, training, imagination ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tools")
    generate_split(root, "train", 24, cfg=SMALL, progress=False)
    generate_split(root, "val", 8, cfg=SMALL, progress=False)
    generate_split(root, "test", 5, cfg=SMALL, progress=False)
    return root


def test_generated_splits_are_complete_and_resumable(tiny_data: Path) -> None:
    meta = json.loads((tiny_data / "meta.json").read_text())
    assert meta["kind"] == "tools" and meta["splits"]["train"]["complete"]
    assert (tiny_data / "train" / "DONE").exists()
    entry = generate_split(tiny_data, "train", 24, cfg=SMALL, progress=False)  # nothing left to do
    assert entry["runs"][-1]["generated"] == 24 and len(entry["runs"]) == 1
    test = load_split(tiny_data, "test")
    assert set(test.arrays["scenario"].astype(str)) == set("ABCDE") and "kit_tools" in test.arrays


def test_shrunk_preset_losses_fall(tiny_data: Path) -> None:
    from tool_synthesis.train import driven_step, make_batch, to_tensors

    torch.manual_seed(0)
    cfg = preset("test")
    model = ToolSynthesisModel(cfg.model)
    t = to_tensors(load_split(tiny_data, "train"))
    idx = torch.arange(8)
    b = make_batch(t, idx, torch.zeros_like(idx), cfg.loss.sil_views)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(40):
        loss, info = driven_step(model, b, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = first or info
    assert info["sil"] < 0.8 * first["sil"], (first, info)
    assert info["task"] < 0.8 * first["task"], (first, info)


def test_training_writes_both_setups_and_resumes(tiny_data: Path, tmp_path: Path) -> None:
    from tool_synthesis.checkpoint import load_model
    from tool_synthesis.train import STAGES, train

    cfg = preset("test")
    out = train(cfg, tiny_data, tmp_path / "run", quiet=True)
    loaded_cfg, models = load_model(out)
    assert set(models) == {"task_driven", "task_unaware"} and loaded_cfg.to_dict() == cfg.to_dict()
    # the task-unaware tool model is the reconstruction stage's, untouched by the task loss
    d, u = models["task_driven"].state_dict(), models["task_unaware"].state_dict()
    assert not torch.equal(d["psi.net.0.weight"], u["psi.net.0.weight"])
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert {r["stage"] for r in log} == set(STAGES)
    # the imagined stages train the predictor on a pool of trial-labelled latents, the tool model frozen
    assert any("pool_pass" in r for r in log if r["stage"] == "driven_imagined")
    last = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    for stage, base in (("driven_imagined", "driven"), ("unaware_imagined", "unaware")):
        a, b = last["best_states"][stage], last["best_states"][base]
        assert torch.equal(a["decoder.net.0.weight"], b["decoder.net.0.weight"])
        assert not torch.equal(a["sigma.net.0.weight"], b["sigma.net.0.weight"])
    assert train(cfg, tiny_data, tmp_path / "run", resume=True, quiet=True) == out  # finished: nothing to redo


def test_bench_writes_both_halves_of_table_3_1(tiny_data: Path, tmp_path: Path) -> None:
    import argparse

    from tool_synthesis.bench import add_arguments, interval, run
    from tool_synthesis.train import train

    r = interval(np.array([1, 1, 0, 0]))
    assert r["success_pct"] == 50.0 and r["ci95_pct"] == pytest.approx(49.0)
    ckpt = train(preset("test"), tiny_data, tmp_path / "run", quiet=True)
    p = argparse.ArgumentParser()
    add_arguments(p)
    out = tmp_path / "bench" / "t"
    args = p.parse_args(
        [
            "--data",
            str(tiny_data),
            "--instances",
            "1",
            "--checkpoint",
            str(ckpt),
            "--out",
            str(out),
            "--max-steps",
            "20",
            "--timing-tasks",
            "1",
        ]
    )
    assert run(args) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    for key in ("task_driven", "task_unaware"):
        assert set(res["selection"][key]) == set("ABCDE") | {"total"}
    for key in ("random_walk", "task_unaware", "task_driven"):
        assert res["imagination"][key]["total"]["n"] == 5
    assert "| total | 5 |" in out.with_suffix(".md").read_text()
    assert (out.parent / "t_morph.png").exists()
    # --timing-only: single imaginations only, their own files
    timing = tmp_path / "bench" / "timing"
    targs = p.parse_args(
        ["--data", str(tiny_data), "--instances", "1", "--checkpoint", str(ckpt), "--out", str(timing)]
        + ["--max-steps", "20", "--timing-tasks", "2", "--timing-only"]
    )
    assert run(targs) == 0
    tres = json.loads(timing.with_suffix(".json").read_text())
    assert "selection" not in tres and tres["timing_one_imagination"]["tasks"] == 2
    assert 0 <= tres["timing_one_imagination"]["max_steps_taken"] <= 20  # --max-steps bounds it
    assert "| 2 |" in timing.with_suffix(".md").read_text()


def test_imagination_raises_the_success_estimate() -> None:
    torch.manual_seed(0)
    model = ToolSynthesisModel(preset("test").model).eval()
    zg, zt = torch.randn(4, model.cfg.z_task), torch.randn(4, model.cfg.z_tool)
    cfg = preset("test").imagine
    before = model.success(zg, zt)
    am = imagine_latents(model, zg, zt, cfg)
    assert (am.success >= before - 1e-6).all() and (am.steps <= cfg.max_steps).all()
    assert ((am.success >= cfg.threshold) | (am.steps == cfg.max_steps)).all()
    one = imagine_latents(model, zg[1:2], zt[1:2], cfg)  # a batch row is imagined as on its own
    assert torch.allclose(one.z[0], am.z[1], atol=1e-5) and int(one.steps[0]) == int(am.steps[1])
    rw = imagine_latents(model, zg, zt, cfg, random_walk=True, generator=torch.Generator().manual_seed(1))
    assert not torch.allclose(rw.z, am.z)


def test_hand_written_success_gradient_matches_autograd() -> None:
    from tool_synthesis.imagine import SuccessGradient

    torch.manual_seed(1)
    model = ToolSynthesisModel(preset("test").model).eval()
    zg, z = torch.randn(5, model.cfg.z_task), torch.randn(5, model.cfg.z_tool, requires_grad=True)
    loss = -torch.log_softmax(model.logits(zg, z), -1)[:, 1].sum()
    (g,) = torch.autograd.grad(loss, z)
    success, g2 = SuccessGradient(model, zg)(z.detach())
    assert torch.allclose(g, g2, atol=1e-6) and torch.allclose(success, model.success(zg, z).detach(), atol=1e-6)


def test_imaginer_returns_a_closed_mesh_and_refuses_bad_images() -> None:
    cfg = preset("test")
    imaginer = Imaginer(cfg, ToolSynthesisModel(cfg.model))
    good = task_image(_open_task(0.6), cfg.model.task_res)
    res = imaginer.imagine(good)
    assert mesh_problems(res.mesh) == [] and 0 <= res.steps <= cfg.imagine.max_steps
    assert len(res.morph) >= 2 and res.morph_steps[-1] == res.steps
    with pytest.raises(InputError, match="32x32"):
        imaginer.imagine(task_image(_open_task(0.6), 64))
    with pytest.raises(InputError, match="RGB"):
        check_task_image(good[..., 0], 32)
    with pytest.raises(InputError, match="uint8"):
        check_task_image(good.astype(np.float32), 32)
    with pytest.raises(InputError, match="silhouette"):
        imaginer.imagine(good, (np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32), np.uint8)))


def test_node_image_conversion_refuses_other_encodings() -> None:
    pytest.importorskip("rclpy")
    from tool_synthesis.node import image_msg_to_rgb
    from workcell.ros.conversions import numpy_to_image

    img = np.zeros((4, 4, 3), np.uint8)
    img[..., 0] = 200
    bgr = numpy_to_image(img[..., ::-1].copy(), "bgr8")
    assert np.array_equal(image_msg_to_rgb(bgr), img)
    with pytest.raises(InputError, match="mono8"):
        image_msg_to_rgb(numpy_to_image(np.zeros((4, 4), np.uint8), "mono8"))


def test_cpu_preset_is_the_shipped_config() -> None:
    path = REPO / "models" / "tool_synthesis_cpu" / "config.json"
    if not path.exists():
        pytest.skip("no shipped tool-synthesis model")
    assert json.loads(path.read_text()) == json.loads(json.dumps(preset("cpu").to_dict()))
