"""dreamup3d_perception.card: ships a run's weights without optimiser state and writes the card."""

import json

import torch

from dreamup3d_perception.card import main
from dreamup3d_perception.checkpoint import load_model, save_checkpoint
from dreamup3d_perception.config import get_preset
from dreamup3d_perception.model import DreamUp3D


def test_card_ships_weights_and_reads_bars(tmp_path):
    torch.manual_seed(0)
    model = DreamUp3D(get_preset("test"))
    run = tmp_path / "run"
    save_checkpoint(run / "last.pt", model, {"train_state": {"iteration": 7, "elapsed_s": 120.0, "threads": 1,
                                                               "optimizer": {"state": {}, "param_groups": []}}})
    (run / "log.jsonl").write_text(json.dumps({"it": 7, "val": {"val_ari_fg": 0.9, "val_msc_fg": 0.7,
                                                                "val_objects": 2.0}}) + "\n")
    ev = tmp_path / "eval_test"
    ev.mkdir()
    (ev / "metrics.json").write_text(json.dumps({"metrics": {"segmentation": {"ari_fg": {"mean": 0.9}},
                                                             "pose": {"acc@0.5": 0.5}}}))
    out = tmp_path / "model"
    assert main(["--run", str(run), "--out", str(out), "--eval", str(ev)]) == 0
    payload = torch.load(out / "model.pt", weights_only=True)
    assert "train_state" not in payload and payload["train_info"]["iteration"] == 7
    loaded = load_model(out / "model.pt")
    for k, v in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k
    card = (out / "MODEL_CARD.md").read_text()
    assert "| 7 | 0.900 | 0.700 |" in card
    assert "**bar: ARI-FG >= 0.85** | met (0.9)" in card
    assert "**bar: box IoU accuracy at 0.5 >= 0.6** | NOT met (0.5)" in card
