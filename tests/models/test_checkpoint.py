import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig, Cascade
from kcalib.models import DEFAULT_MODEL, Calibrator, load_default_model, load_model

SMALL = CalibDNNConfig(image_size=(32, 96), width=4, aggregation_pool=1, head_grid=(1, 2))


def test_load_model_by_name_path_or_default_and_cascades(tmp_path):
    assert load_default_model().config == load_model(DEFAULT_MODEL).config == load_model("cpu-small-late").config
    torch.manual_seed(0)
    model = CalibDNN(SMALL)
    model.save(tmp_path / "model.pt")
    loaded = load_model(tmp_path / "model.pt")
    assert isinstance(loaded, CalibDNN) and all(
        torch.equal(a, b) for a, b in zip(model.state_dict().values(), loaded.state_dict().values(), strict=True)
    )
    Cascade([model, CalibDNN(SMALL)]).save(tmp_path / "cascade.pt")
    cascade = load_model(tmp_path / "cascade.pt")
    assert isinstance(cascade, Cascade) and len(cascade.stages) == 2
    assert isinstance(loaded, Calibrator) and isinstance(cascade, Calibrator)


def test_missing_checkpoint_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="model checkpoint not found: .*nothing.pt"):
        load_model(tmp_path / "nothing.pt")
    with pytest.raises(FileNotFoundError, match="no-such-model"):
        load_model("no-such-model")
