import json

import pytest
import torch

from models import checkpoint as ckpt_io
from models.config import CheckpointError, ModelConfig
from models.networks import ViNGNet


def cfg(encoder="compact", fusion="late", w=48, h=36, latent=32):
    return ModelConfig(encoder, fusion, w, h, latent, 32, 50, [8, 16, 16, 32])


@pytest.mark.parametrize(
    "encoder, fusion",
    [("compact", "late"), ("compact", "early"), ("paper", "early"), ("paper", "late")],
)
def test_shapes_and_expected_distance(encoder, fusion):
    torch.manual_seed(0)
    m = ViNGNet(cfg(encoder, fusion, 64, 48)).eval()
    a = torch.randint(0, 255, (3, 48, 64, 3), dtype=torch.uint8)
    b = torch.randint(0, 255, (3, 48, 64, 3), dtype=torch.uint8)
    with torch.no_grad():
        logits, pose = m(a, b)
        d = m.expected_distance(logits)
    assert logits.shape == (3, 51) and pose.shape == (3, 3)
    assert torch.all((d >= 0) & (d <= 50))
    if fusion == "late":
        e = m.embed(a)
        assert e.shape == (3, 32)
    else:
        with pytest.raises(ValueError):
            m.embed(a)


def test_paper_encoder_is_mobilenet_with_1024_latent():
    m = ViNGNet(ModelConfig("paper", "early", 160, 120, 1024, 256, 50, [32, 64, 128, 256]))
    assert m.encoder.features[0][0].in_channels == 6  # the pair stacked
    assert m.encoder.fc[2].out_features == 1024
    assert len([x for x in m.traversability_head if isinstance(x, torch.nn.Linear)]) == 3


def test_indexed_pair_head_equals_gathered_pairs():
    torch.manual_seed(0)
    m = ViNGNet(cfg()).eval()
    e = torch.randn(10, 32)
    ii, jj = torch.tensor([0, 3, 9, 9]), torch.tensor([1, 3, 0, 5])
    with torch.no_grad():
        a = m.pair_head(e[ii], e[jj])
        b = m.pair_head_indexed(e, ii, jj)
    assert torch.allclose(a[0], b[0], atol=1e-5) and torch.allclose(a[1], b[1], atol=1e-5)


def test_bad_model_config():
    with pytest.raises(ValueError, match="encoder"):
        cfg(encoder="resnet")
    with pytest.raises(ValueError, match="fusion"):
        cfg(fusion="middle")


def test_checkpoint_round_trip_and_refusals(tmp_path):
    torch.manual_seed(0)
    m = ViNGNet(cfg()).eval()
    ck = ckpt_io.publish(
        m, tmp_path / "checkpoints", {"parent": None, "metrics": {"ordering_acc": 0.9}}
    )
    assert ck.path.name == ck.id and (ck.path / "model.safetensors").is_file()
    assert not list((tmp_path / "checkpoints").glob(".tmp-*"))
    back = ckpt_io.load(ck.path, expect=cfg())
    x = torch.randint(0, 255, (2, 36, 48, 3), dtype=torch.uint8)
    with torch.no_grad():
        assert torch.equal(m(x, x)[0], back.model(x, x)[0])
    card = json.loads((ck.path / "checkpoint.json").read_text())
    assert (
        card["sha256"]
        and card["config"]["fusion"] == "late"
        and card["metrics"]["ordering_acc"] == 0.9
    )
    assert [c["id"] for c in ckpt_io.listing(tmp_path / "checkpoints")] == [ck.id]
    with pytest.raises(CheckpointError, match="another model config: fusion 'late'"):
        ckpt_io.load(ck.path, expect=cfg(fusion="early"))
    data = bytearray((ck.path / "model.safetensors").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (ck.path / "model.safetensors").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="damaged"):
        ckpt_io.load(ck.path)
    with pytest.raises(CheckpointError, match="not a ving checkpoint"):
        ckpt_io.load(tmp_path)
    (ck.path / "checkpoint.json").write_text("{broken")
    with pytest.raises(CheckpointError, match="damaged"):
        ckpt_io.load(ck.path)
