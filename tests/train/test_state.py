import pytest
import torch

from kcalib import CalibDNN
from kcalib.models.calibdnn import CalibDNNConfig
from kcalib.train import TrainState


def test_train_state_owns_its_format(tmp_path):
    model = CalibDNN(CalibDNNConfig(image_size=(32, 96), width=4))
    state = TrainState(model.checkpoint(), {"state": {}}, {"last_epoch": 0}, 1, 2, 3, torch.get_rng_state(), {})
    state.save(tmp_path / "last.pt")
    again = TrainState.load(tmp_path / "last.pt")
    assert (again.epoch, again.step_in_epoch, again.global_step) == (1, 2, 3)
    assert torch.equal(again.rng, state.rng) and not (tmp_path / "last.pt.tmp").exists()
    assert isinstance(CalibDNN.load(tmp_path / "last.pt"), CalibDNN)  # the model inside a training state
    model.save(tmp_path / "model.pt")
    with pytest.raises(ValueError, match="not a kcalib training checkpoint"):
        TrainState.load(tmp_path / "model.pt")
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        TrainState.load(tmp_path / "none.pt")
